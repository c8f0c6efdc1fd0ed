"""The safety layer: implausible samples never reach the actuator (ROS-free)."""

from __future__ import annotations

import math

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from precision_stage_ros.model.safety import Fault, SupervisedController
from precision_stage_ros.params.values import controller_params_from_values


def supervised(**overrides):
    return SupervisedController(controller_params_from_values(overrides))


def warm(ctrl, samples=20):
    for k in range(samples):
        ctrl.step(k, 1e-7 * k)
    return samples


@pytest.mark.parametrize(
    ("make_bad", "fault"),
    [
        (lambda k: (k, math.nan), Fault.NON_FINITE_POSITION),
        (lambda k: (k, math.inf), Fault.NON_FINITE_POSITION),
        (lambda k: (k, 0.5), Fault.POSITION_JUMP),
        (lambda k: (k - 1, 1e-7 * (k - 1)), Fault.DUPLICATE_SAMPLE),
        (lambda k: (k - 5, 1e-7 * (k - 5)), Fault.OUT_OF_ORDER_SAMPLE),
    ],
    ids=["nan", "inf", "jump", "duplicate", "out-of-order"],
)
def test_bad_sample_holds_safe_force_and_counts(make_bad, fault):
    ctrl = supervised(safe_force_n=0.25)
    k = warm(ctrl)
    theta = list(ctrl.controller.estimates)
    out, got, count, latched = ctrl.step(*make_bad(k))
    assert got is fault and count == 1 and not latched
    assert out.force_n == 0.25 and math.isfinite(out.force_n)
    assert not out.adaptation_active and ctrl.controller.estimates == theta
    # The next good sample is run normally.
    good = ctrl.step(k, 1e-7 * k)
    assert good.fault is Fault.NONE and good.fault_count == 1


def test_consecutive_faults_latch_until_reset():
    ctrl = supervised(fault_latch_count=3)
    k = warm(ctrl)
    for i in range(3):
        result = ctrl.step(k + i, math.nan)
    assert result.latched and ctrl.latched
    held = ctrl.step(k + 3, 1e-7 * (k + 3))  # a good sample, but latched
    assert held.fault is Fault.LATCHED and held.output.force_n == 0.0
    assert ctrl.reset_fault()
    resumed = ctrl.step(k + 4, 1e-7 * (k + 4))
    assert resumed.fault is Fault.NONE and not resumed.latched


def test_isolated_faults_do_not_latch():
    ctrl = supervised(fault_latch_count=2)
    k = warm(ctrl)
    for i in range(0, 20, 2):
        ctrl.step(k + i, math.nan)
        ctrl.step(k + i + 1, 1e-7 * (k + i + 1))
    assert not ctrl.latched and ctrl.fault_count == 10


def test_watchdog_latches():
    ctrl = supervised()
    warm(ctrl)
    ctrl.watchdog_expired()
    assert ctrl.latched and ctrl.latch_reason is Fault.ENCODER_TIMEOUT


def test_slew_limit_bounds_the_change_and_freezes_adaptation():
    ctrl = supervised(slew_rate_limit_n_per_s=1000.0)  # 0.1 N per sample at 10 kHz
    previous = 0.0
    frozen = 0
    for k in range(50):
        out = ctrl.step(k, 2e-4).output  # a 0.2 mm step demands a large force
        assert abs(out.force_n - previous) <= 0.1 + 1e-12
        frozen += out.saturated and not out.adaptation_active
        previous = out.force_n
    assert frozen > 0


def test_restart_mid_run_has_no_velocity_spike():
    # A controller that first sees the stage at 1 mm, sample 5000, starts from v̂ = 0.
    ctrl = supervised()
    out = ctrl.step(5000, 1e-3).output
    assert out.velocity_estimate_m_per_s == 0.0


samples = st.lists(
    st.tuples(
        st.integers(min_value=0, max_value=60),
        st.one_of(
            st.floats(allow_nan=True, allow_infinity=True),
            st.floats(min_value=-1e-2, max_value=1e-2),
        ),
    ),
    min_size=1,
    max_size=120,
)


@settings(max_examples=200, deadline=None)
# Found by this test: a finite but absurd position overflowed math.sin's phase.
@example(sequence=[(0, 1.430558742878514e305)], limit=1.0, mode="fixed")
@given(
    sequence=samples,
    limit=st.floats(min_value=1e-3, max_value=100.0),
    mode=st.sampled_from(["fixed", "adaptive"]),
)
def test_no_encoder_sequence_gives_a_non_finite_or_excessive_force(sequence, limit, mode):
    ctrl = supervised(force_limit_n=limit, mode=mode)
    for k, q in sequence:
        out = ctrl.step(k, q).output
        assert math.isfinite(out.force_n)
        assert abs(out.force_n) <= limit
        for th, lo, hi in zip(
            ctrl.controller.estimates, ctrl.params.lower_bounds, ctrl.params.upper_bounds
        ):
            assert lo <= th <= hi


def test_reset_without_a_latched_fault_changes_nothing():
    ctrl = supervised()
    warm(ctrl)
    twin = supervised()
    warm(twin)
    assert not ctrl.reset_fault()
    for k in range(20, 40):
        assert ctrl.step(k, 1e-7 * k) == twin.step(k, 1e-7 * k)

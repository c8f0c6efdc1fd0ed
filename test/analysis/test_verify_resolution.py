"""verify's measurement where the answer is hard: each measured figure against the
exact margins of the loop's analytic model (which test_margins.py checks against a
model of its own), with the shipped stage's friction, ripple, disturbance and sensor
noise on. A figure is within the acceptance (GM and |S|max 1 dB, |S|max's frequency
2 %, PM 3°) or it is "not resolved" with its reason; here each is resolved.

And the same measured on the old grid (60 log-spaced lines, no dense lines), which
must not give those figures: the lines miss what matters."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from precision_stage_ros.analysis.frf import estimate_frf
from precision_stage_ros.analysis.verify import Limits, verify
from precision_stage_ros.analysis.verify_plan import Measurement, plan
from precision_stage_ros.analysis.verify_text import format_verify
from precision_stage_ros.errors import ConfigError
from precision_stage_ros.evaluate.simulation import simulate
from precision_stage_ros.params.config import Scenario, load_scenario
from precision_stage_ros.params.modes import ControlMode

EXAMPLE = Path(__file__).resolve().parents[2] / "config" / "flexible_stage.yaml"
HARD = {
    "600 Hz mode, ζ 0.01": {
        "flexible_mode_frequency_hz": 600.0,
        "flexible_mode_damping_ratio": 0.01,
    },
    # Non-collocated: the phase drops by 180° through the mode, and the loop is still
    # stable (at 250 Hz, as shipped, it is not: test_margins.py).
    "encoder on the load, 400 Hz mode": {
        "encoder_location": "load",
        "flexible_mode_frequency_hz": 400.0,
        "flexible_mode_damping_ratio": 0.05,
    },
    "3 samples of delay": {"actuator_delay_samples": 3},
}


def frozen_at_theta0(scenario: Scenario, how: Measurement | None = None, old_grid=False):
    """The frozen-at-θ₀ case of verify, measured as verify plans it (or on the old grid:
    the scenario's own log-spaced lines only)."""
    ctrl = scenario.controller
    how = how or Measurement()
    the_plan = plan(scenario, [ctrl.initial_estimates], how)
    params = the_plan.controller
    if old_grid:
        from precision_stage_ros.analysis.verify_plan import with_controller

        params = with_controller(
            params,
            excitation_extra_lines_hz=[0.0],
            excitation_min_hz=3.0,
            excitation_max_hz=2000.0,
            excitation_lines=60,
        )
    params = replace(params, mode=ControlMode.FIXED)
    measured = Scenario(stage=the_plan.stage, controller=params, source="test")
    trace = simulate(measured.stage, params)
    return estimate_frf(
        trace.excitation_n,
        trace.force_n,
        trace.measured_position_m,
        params,
        transient_periods=how.transient_periods,
        scenario=measured,
    )


def assert_within_acceptance(response):
    m, exact = response.margins, response.model_margins
    assert exact is not None and exact.instability is None and not response.instability
    assert m.unknown == {}, m.unknown
    if math.isinf(exact.gain_margin_db):
        assert math.isinf(m.gain_margin_db)
    else:
        assert m.gain_margin_db == pytest.approx(exact.gain_margin_db, abs=1.0)
    assert m.phase_margin_deg == pytest.approx(exact.phase_margin_deg, abs=3.0)
    assert m.sensitivity_peak_db == pytest.approx(exact.sensitivity_peak_db, abs=1.0)
    if sharp_peak(response):  # a flat top has no frequency to speak of
        assert m.sensitivity_peak_hz == pytest.approx(exact.sensitivity_peak_hz, rel=0.02)


def sharp_peak(response) -> bool:
    """|S| of the model falls by 1 dB within ±5 % of its peak."""
    import numpy as np

    dense = response.model_dense
    f, s_db = dense["f"], 20 * np.log10(np.abs(dense["S"]))
    peak = response.model_margins.sensitivity_peak_hz
    near = (f > 0.95 * peak) & (f < 1.05 * peak)
    return float(np.max(s_db[near]) - np.min(s_db[near])) >= 1.0


def assert_old_grid_misses(response):
    """The old grid gives a figure only where it is right, and here it cannot give all."""
    m, exact = response.margins, response.model_margins
    assert set(m.unknown) & {"gain_margin_db", "phase_margin_deg", "sensitivity_peak_db"}
    for reason in m.unknown.values():
        assert reason.startswith("not resolved: ")
    for name, tolerance in (("gain_margin_db", 1.0), ("phase_margin_deg", 3.0)):
        if name not in m.unknown and math.isfinite(getattr(exact, name)):
            assert getattr(m, name) == pytest.approx(getattr(exact, name), abs=tolerance)


@pytest.mark.parametrize("case", list(HARD))
def test_a_hard_loop_is_measured_to_its_exact_margins(case):
    scenario = load_scenario(EXAMPLE, overrides={"stage": HARD[case]})
    response = frozen_at_theta0(scenario)
    assert response.operating_point.friction_constant
    assert_within_acceptance(response)
    assert_old_grid_misses(frozen_at_theta0(scenario, old_grid=True))


def test_the_rigid_benchmark_is_measured_to_its_exact_margins():
    # Smooth everywhere: no grid misses anything here, and no figure may be worse for
    # the dense lines.
    scenario = load_scenario(
        overrides={
            "controller": {
                "excitation": "multisine",
                "excitation_amplitude_n": 0.3,
                "excitation_min_hz": 3.0,
                "excitation_max_hz": 2000.0,
                "excitation_lines": 60,
            }
        }
    )
    response = frozen_at_theta0(scenario)
    assert_within_acceptance(response)
    assert math.isinf(response.model_margins.gain_margin_db)
    # The old grid alone resolves this smooth loop; what the old verify did besides,
    # measuring while the reference reverses (the benchmark's friction on), does not:
    # the crossover's lines are not trusted there, and the figure is not given.
    old = frozen_at_theta0(
        scenario, Measurement(operating_point="reference", realizations=2), old_grid=True
    )
    assert_old_grid_misses(old)
    assert "phase_margin_deg" in old.margins.unknown


def test_the_shipped_example_as_issue_26_asks():
    """Friction, ripple, disturbance and reference on, as shipped: the fixed loop and
    the loop frozen at θ̂ within the acceptance of the exact model, and no FAIL."""
    cases, the_plan = verify(load_scenario(EXAMPLE))
    for case in cases[:2]:
        assert_within_acceptance(case.response)
    assert not any(c.failures for c in cases), format_verify(cases, Limits(), the_plan)
    # The live cases: judged on the frozen-time model along θ̂(t), which moves little.
    for case in cases[2:]:
        assert case.trajectory is not None and len(case.trajectory.times_s) >= 20
        gm, _ = case.trajectory.worst("gain_margin_db")
        assert gm == pytest.approx(cases[0].response.model_margins.gain_margin_db, abs=1.0)


def test_friction_while_the_reference_reverses_gives_no_verdict_from_its_lines():
    # Measured during the tracking reference, the friction relay distorts the lines
    # (the old verify failed the frozen-θ̂ case at −3.5 dB on them): untrusted, so
    # unknown, never a FAIL.
    cases, _ = verify(
        load_scenario(EXAMPLE), how=Measurement(operating_point="reference", realizations=2)
    )
    frozen = cases[1].response
    assert frozen.operating_point.kind == "tracking reference"
    assert not frozen.operating_point.friction_constant
    assert not cases[1].failures
    assert cases[1].verdict == "unknown" and cases[1].unknowns


def test_an_unstable_loop_gets_no_margins_and_fails_with_its_cause():
    load = load_scenario(EXAMPLE, overrides={"stage": {"encoder_location": "load"}})
    response = frozen_at_theta0(load, Measurement(operating_point="standstill", realizations=2))
    assert response.instability and "closed-loop pole at |z| = 1.0054" in response.instability
    cases, _ = verify(load, how=Measurement(operating_point="standstill", realizations=2))
    assert all(c.verdict == "FAIL" for c in cases[:2])
    assert "unstable" in cases[0].failures[0]


def test_an_under_resolved_measurement_says_so_instead_of_a_margin():
    # A 0.5 s period (2 Hz grid) and only the log-spaced lines: the 600 Hz mode with
    # ζ 0.005 is 6 Hz wide and sits between lines.
    scenario = load_scenario(
        EXAMPLE,
        overrides={
            "stage": {"flexible_mode_frequency_hz": 600.0, "flexible_mode_damping_ratio": 0.005}
        },
    )
    response = frozen_at_theta0(scenario, old_grid=True)
    assert (
        "sensitivity_peak_db" in response.margins.unknown
        or "gain_margin_db" in response.margins.unknown
    )
    for reason in response.margins.unknown.values():
        assert "not resolved" in reason and " Hz" in reason
    assert all(math.isnan(getattr(response.margins, n)) for n in response.margins.unknown)


def test_bad_measurements_are_refused_and_a_band_that_misses_the_model_is_named(capsys):
    from precision_stage_ros.app.cli import main

    example = str(EXAMPLE)
    for argv, needle in (
        (["--realizations", "1"], "--realizations: value 1 must be at least 2"),
        (["--periods", "1"], "--periods: value 1 must be at least 2"),
        (["--travel-m", "0", "0.01"], "--travel-m: the ramp at"),
        (["--ramp-velocity-m-per-s", "0.2"], "more than 80% of force_limit_n"),
    ):
        assert main(["verify", "--params-file", example, *argv]) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1 and needle in err, err
    scenario = load_scenario(
        EXAMPLE, overrides={"controller": {"excitation_min_hz": 3.0, "excitation_max_hz": 150.0}}
    )
    the_plan = plan(scenario, [scenario.controller.initial_estimates], Measurement())
    (warning,) = the_plan.warnings
    assert "leaves out what the model predicts" in warning
    assert "249.9 Hz" in warning and "447.8 Hz" in warning
    with pytest.raises(ConfigError, match="--operating-point"):
        plan(scenario, [scenario.controller.initial_estimates], Measurement(operating_point="x"))

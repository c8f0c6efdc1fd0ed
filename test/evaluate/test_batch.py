"""A batch of scenarios gives each scenario's own simulate figures."""

from __future__ import annotations

import random
from dataclasses import replace

import numpy as np
import pytest

from precision_stage_ros.evaluate.batch import sample_times, simulate_batch, structure_of
from precision_stage_ros.evaluate.simulation import simulate, true_errors
from precision_stage_ros.model.metrics import tracking_metrics
from precision_stage_ros.params.config import load_scenario
from precision_stage_ros.params.modes import ControlMode


def random_scenarios(count: int, seed: int, duration_s: float = 0.3):
    """Scenarios of a few structures with random values; a third saturate (a force
    limit below what the reference needs), some need the supervisor."""
    base = load_scenario()
    rng = random.Random(seed)
    out = []
    for i in range(count):
        stage = replace(
            base.stage,
            duration_s=duration_s,
            mass_kg=rng.uniform(0.4, 1.0),
            coulomb_friction_n=rng.uniform(0.2, 0.9),
            ripple_sin_n=(rng.uniform(0.0, 0.5),),
            disturbance_amplitude_n=rng.uniform(0.0, 0.4),
            encoder_resolution_m=rng.choice([1e-9, 5e-9, 2e-8]),
        )
        ctrl = replace(
            base.controller,
            mode=rng.choice([ControlMode.FIXED, ControlMode.ADAPTIVE]),
            ks_n_s_per_m=rng.uniform(20.0, 90.0),
            lambda_per_s=rng.uniform(30.0, 120.0),
            leakage_sigma_per_s=rng.choice([0.0, 0.05, 2.0]),
            force_limit_n=rng.choice([0.6, 1.2, 5.0]),
        )
        if i % 7 == 3:  # another structure: a delay line, a current loop, a flexible mode
            stage = replace(
                stage,
                actuator_delay_samples=2,
                current_loop_bandwidth_hz=1500.0,
                flexible_mode_frequency_hz=rng.uniform(300.0, 900.0),
                flexible_mode_damping_ratio=0.05,
            )
        if i % 11 == 5:  # an implausible-jump limit the run crosses: the supervisor's case
            ctrl = replace(ctrl, max_position_jump_m=1e-7)
        out.append((stage, ctrl))
    return out


def figures(time_s, error_m, force_n, saturated):
    return tracking_metrics(time_s=time_s, error_m=error_m, force_n=force_n, saturated=saturated)


def test_each_scenario_equals_its_own_simulate():
    scenarios = random_scenarios(60, seed=12)
    results = simulate_batch(scenarios)
    saturating = supervised = 0
    for (stage, ctrl), result in zip(scenarios, results):
        trace = simulate(stage, ctrl)
        want = trace.metrics()
        got = figures(sample_times(stage), result.error_m, result.force_n, result.saturated)
        assert got.saturated_samples == want.saturated_samples
        for name in ("rms_error_um", "peak_error_um", "max_force_n"):
            assert getattr(got, name) == pytest.approx(
                getattr(want, name), rel=1e-12, abs=0.0, nan_ok=True
            )
        assert result.final_estimates == pytest.approx(
            trace.final_estimates, rel=1e-12, nan_ok=True
        )
        # The true error, which the criteria judge: the same statements, the same bits.
        np.testing.assert_array_equal(result.true_error_m, true_errors(trace, ctrl))
        saturating += want.saturated_samples > 0
        supervised += result.supervised
    # The sample covers what it says: saturating runs, and runs the supervisor took.
    assert saturating >= 10 and 1 <= supervised < 20


def test_the_benchmark_to_the_bit():
    base = load_scenario()
    pairs = [(base.stage, base.with_mode(mode).controller) for mode in ControlMode]
    for (stage, ctrl), result in zip(pairs, simulate_batch(pairs)):
        trace = simulate(stage, ctrl)
        assert not result.supervised
        assert np.array_equal(result.error_m, trace.error_m)
        assert np.array_equal(result.force_n, trace.force_n)
        assert np.array_equal(result.true_error_m, trace.true_position_m - trace.reference_m)
        assert result.final_estimates == trace.final_estimates


def test_one_structure_one_kernel_and_values_as_columns():
    base = load_scenario()
    a, row_a = structure_of(base.stage, base.controller)
    b, row_b = structure_of(replace(base.stage, mass_kg=0.8), base.controller)
    assert a == b and row_a != row_b
    c, _ = structure_of(replace(base.stage, actuator_delay_samples=1), base.controller)
    assert c != a


def test_without_numba_every_scenario_is_simulate():
    scenarios = random_scenarios(3, seed=1, duration_s=0.05)
    for (stage, ctrl), result in zip(scenarios, simulate_batch(scenarios, use_numba=False)):
        assert result.supervised
        assert np.array_equal(result.error_m, simulate(stage, ctrl).error_m)

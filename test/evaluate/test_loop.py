"""The generated closed loop is bit-for-bit the objects' loop, or it steps aside."""

from __future__ import annotations

from array import array

import numpy as np
import pytest

from precision_stage_ros.evaluate import simulation
from precision_stage_ros.evaluate.loop import NeedsSupervision, compile_closed_loop
from precision_stage_ros.params.config import load_scenario

# Every per-sample record of the trace.
FIELDS = (*simulation.SimulationTrace.SIGNALS, "estimates")

SCENARIOS = {
    "benchmark-adaptive": ({"duration_s": 0.5}, {}),
    "benchmark-fixed": ({"duration_s": 0.5}, {"mode": "fixed"}),
    "two-harmonics": (
        {
            "duration_s": 0.3,
            "ripple_sin_n": [0.32, 0.05],
            "ripple_cos_n": [-0.2, 0.02],
            "noise_sin_amplitudes_m": [4e-9, 1e-9],
            "noise_sin_frequencies_hz": [997.0, 331.0],
            "noise_cos_amplitudes_m": [],
            "noise_cos_frequencies_hz": [],
            "initial_position_m": 1.0e-5,
        },
        {
            "ripple_harmonics": 2,
            "adaptation_gains": [2e2, 5e3, 5e2, 2e3, 4e2, 4e2, 1e2, 1e2],
            "initial_estimates": [0.45, 10.0, 180.0, 0.2, 0.0, 0.0, 0.0, 0.0],
            "lower_bounds": [0.2, 0.0, 50.0, 0.0, -1.0, -1.0, -1.0, -1.0],
            "upper_bounds": [1.2, 50.0, 500.0, 1.5, 1.0, 1.0, 1.0, 1.0],
            "reference_amplitudes_m": [4e-4, 1.5e-4, 2e-5],
            "reference_frequencies_hz": [2.0, 5.0, 17.0],
        },
    ),
    # Every plant feature of issue 9 on: the delay line, the current loop and the
    # two bodies (exactly discretised), with the encoder on either body.
    "actuator-flexible-motor": (
        {
            "duration_s": 0.2,
            "actuator_delay_samples": 2,
            "current_loop_bandwidth_hz": 1500.0,
            "flexible_mode_frequency_hz": 400.0,
            "flexible_mode_damping_ratio": 0.05,
            "flexible_mode_mass_ratio": 0.3,
        },
        {},
    ),
    "flexible-load-encoder": (
        {
            "duration_s": 0.2,
            "flexible_mode_frequency_hz": 600.0,
            "flexible_mode_damping_ratio": 0.1,
            "encoder_location": "load",
        },
        {},
    ),
    "excited": (
        {"duration_s": 0.2, "flexible_mode_frequency_hz": 300.0},
        {
            "excitation": "multisine",
            "excitation_amplitude_n": 0.2,
            "excitation_min_hz": 20.0,
            "excitation_max_hz": 2000.0,
            "excitation_period_samples": 1000,
            # The reference's 1 Hz harmonics would take every line of a 10 Hz grid.
            "reference_amplitudes_m": [0.0, 0.0],
        },
    ),
    "saturating": ({"duration_s": 0.2}, {"force_limit_n": 0.5}),
    "slew-limited": ({"duration_s": 0.2}, {"slew_rate_limit_n_per_s": 200.0}),
}


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_fast_loop_equals_the_objects(name, monkeypatch):
    stage, controller = SCENARIOS[name]
    sc = load_scenario(overrides={"stage": stage, "controller": controller})
    reference = simulation._simulate_objects(sc.stage, sc.controller, True)

    def no_fallback(*_args):
        raise AssertionError("the fast loop fell back to the objects")

    monkeypatch.setattr(simulation, "_simulate_objects", no_fallback)
    fast = simulation.simulate(sc.stage, sc.controller, record_estimates=True)
    for field in FIELDS:
        assert np.array_equal(getattr(fast, field), getattr(reference, field)), field
    assert fast.final_estimates == reference.final_estimates
    if name == "saturating":
        assert fast.saturated.any()
    if name == "slew-limited":
        assert fast.saturated.any() and (np.abs(np.diff(fast.force_n)) <= 200.0e-4 + 1e-15).all()


def test_a_rejected_sample_sends_the_run_to_the_supervised_objects():
    sc = load_scenario(
        overrides={"stage": {"duration_s": 0.1}, "controller": {"max_position_jump_m": 1e-9}}
    )
    n = sc.stage.samples
    cols = [array("d", bytes(8 * n)) for _ in range(10)]
    with pytest.raises(NeedsSupervision):
        compile_closed_loop(sc.stage, sc.controller)(*cols, bytearray(n), bytearray(n), None)
    fast = simulation.simulate(sc.stage, sc.controller, record_estimates=True)
    objects = simulation._simulate_objects(sc.stage, sc.controller, True)
    assert np.array_equal(fast.force_n, objects.force_n)
    assert (fast.force_n == 0.0).any()  # the supervisor held the safe force

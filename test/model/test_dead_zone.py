"""The adaptation dead zone (issue 27): no update of θ̂ while |s| is inside it.

From first principles: with the stage at rest (no reference, no disturbance, no
friction or ripple), s is made by the encoder alone (its 10 nm counts and its 4 nm and
2 nm sines), and |s| stays far below 1 mm/s: a dead zone of 1 mm/s leaves θ̂ at θ₀ to
the bit, while without it the noise moves θ̂ (the drift the lesson warns of). While
tracking, |s| leaves the zone and adaptation goes on. A log made with the zone on
replays exactly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from precision_stage_ros.app.cli import main
from precision_stage_ros.evaluate.simulation import simulate
from precision_stage_ros.params.config import load_scenario
from precision_stage_ros.params.modes import ControlMode

AT_REST = {
    "duration_s": 1.0,
    "coulomb_friction_n": 0.0,
    "ripple_sin_n": [0.0],
    "ripple_cos_n": [0.0],
    "disturbance_amplitude_n": 0.0,
}
ZONE_M_PER_S = 1e-3


def at_rest(zone: float):
    return load_scenario(
        overrides={
            "stage": AT_REST,
            "controller": {
                "reference_amplitudes_m": [0.0, 0.0],
                "adaptation_dead_zone_m_per_s": zone,
                # No friction compensation either: f̂_c tanh(v̂/v_s) would turn the
                # noise in v̂ into a force (a relay), and move the stage by itself.
                "initial_estimates": [0.45, 10.0, 180.0, 0.0, 0.0, 0.0],
            },
        }
    ).with_mode(ControlMode.ADAPTIVE)


def test_inside_the_zone_the_encoder_noise_moves_no_estimate():
    zoned = at_rest(ZONE_M_PER_S)
    trace = simulate(zoned.stage, zoned.controller, record_estimates=True)
    s = np.asarray(trace.columns["s"])
    # The noise's own bound: |s| = |v̂ + λ e| with e of a few counts and v̂ of a few
    # counts per sample through the 400 Hz filter, far inside 1 mm/s.
    assert np.max(np.abs(s)) < 0.2 * ZONE_M_PER_S
    assert trace.estimates is not None
    assert np.array_equal(trace.estimates[-1], np.array(zoned.controller.initial_estimates))
    assert not any(trace.columns["act"])
    # Without the zone, the same noise moves them.
    free = at_rest(0.0)
    drift = simulate(free.stage, free.controller, record_estimates=True).estimates
    assert drift is not None
    assert not np.array_equal(drift[-1], np.array(free.controller.initial_estimates))


def test_while_tracking_the_loop_still_adapts_and_the_default_is_the_benchmark():
    tracking = load_scenario(
        overrides={"controller": {"adaptation_dead_zone_m_per_s": 1e-4}}
    ).with_mode(ControlMode.ADAPTIVE)
    trace = simulate(tracking.stage, tracking.controller)
    active = np.asarray(trace.columns["act"], dtype=bool)
    s = np.abs(np.asarray(trace.columns["s"]))
    assert active.any() and (~active).any()
    assert np.all(s[active] > 1e-4)  # every update was outside the zone
    benchmark = load_scenario().with_mode(ControlMode.ADAPTIVE)
    off = simulate(benchmark.stage, benchmark.controller)
    assert off.final_estimates != trace.final_estimates


@pytest.mark.parametrize("zone", ["2e-4"])
def test_a_log_made_with_the_zone_replays_exactly(tmp_path, capsys, zone):
    log = tmp_path / "zoned.mcap"
    argv = [
        "simulate",
        "--mode",
        "adaptive",
        "--set",
        f"controller.adaptation_dead_zone_m_per_s={zone}",
    ]
    assert main([*argv, "--set", "stage.duration_s=0.5", "--mcap", str(log)]) == 0
    capsys.readouterr()
    assert main(["replay", str(log), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["max_command_difference_n"] == 0.0 and out["max_estimate_difference"] == 0.0

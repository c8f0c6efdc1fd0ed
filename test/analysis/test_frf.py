"""The frequency response measured in the closed loop agrees with the loop's analytic
sampled model (analysis/linear_model.py: python-control, written from the physics and
the law, not by running the simulation again): within 0.5 dB and 3° at every line
where the coherence is > 0.99, and the margins within 5 %."""

from __future__ import annotations

import math

import control  # a test requirement (requirements/dev.txt), and frf's extra
import numpy as np
import pytest

from precision_stage_ros.analysis import linear_model
from precision_stage_ros.analysis.frf import measure_frf
from precision_stage_ros.errors import LogError
from precision_stage_ros.evaluate.simulation import simulate
from precision_stage_ros.io.offline_log import write_simulation_log
from precision_stage_ros.params.config import load_scenario
from precision_stage_ros.params.modes import ControlMode

DT_S = 1e-4
MASS_KG, DAMPING, STIFFNESS = 0.65, 18.0, 250.0
# A linear loop: no friction, ripple, disturbance or sensor noise, the reference held
# at 0, a fine encoder; the fixed controller with θ₀ = the true m, b, k.
LINEAR_STAGE = {
    "duration_s": 2.0,
    "coulomb_friction_n": 0.0,
    "ripple_sin_n": [0.0],
    "ripple_cos_n": [0.0],
    "disturbance_amplitude_n": 0.0,
    "noise_sin_amplitudes_m": [0.0],
    "noise_cos_amplitudes_m": [0.0],
    "encoder_resolution_m": 1e-12,
}
CONTROLLER = {
    "excitation": "multisine",
    "excitation_amplitude_n": 0.5,
    "excitation_min_hz": 5.0,
    "excitation_max_hz": 3000.0,
    "excitation_lines": 40,
    "excitation_period_samples": 2000,
    "reference_amplitudes_m": [0.0, 0.0],
    "initial_estimates": [MASS_KG, DAMPING, STIFFNESS, 0.0, 0.0, 0.0],
    "lower_bounds": [0.2, 0.0, 0.0, 0.0, -1.0, -1.0],
}


def measured(tmp_path, stage: dict):
    scenario = load_scenario(
        overrides={"stage": {**LINEAR_STAGE, **stage}, "controller": CONTROLLER}
    ).with_mode(ControlMode.FIXED)
    trace = simulate(scenario.stage, scenario.controller, record_estimates=True)
    path = tmp_path / "excited.mcap"
    write_simulation_log(path, scenario, trace)
    return measure_frf(path)


def scenario_of(stage: dict):
    return load_scenario(
        overrides={"stage": {**LINEAR_STAGE, **stage}, "controller": CONTROLLER}
    ).with_mode(ControlMode.FIXED)


def at(system, frequencies_hz: np.ndarray) -> np.ndarray:
    return linear_model.frequency_response(system, frequencies_hz, DT_S)


def assert_agrees(result, model):
    good = result.coherence > 0.99
    assert good.sum() >= 20, result.coherence  # most lines are measured cleanly
    f = result.frequencies_hz[good]
    ratio = result.responses["P"][good] / at(model, f)
    gain_db, phase_deg = 20 * np.log10(np.abs(ratio)), np.degrees(np.angle(ratio))
    worst = int(np.argmax(np.abs(gain_db)))
    assert np.max(np.abs(gain_db)) < 0.5, (f[worst], gain_db[worst])
    worst = int(np.argmax(np.abs(phase_deg)))
    assert np.max(np.abs(phase_deg)) < 3.0, (f[worst], phase_deg[worst])


def test_the_measured_rigid_plant_is_the_model(tmp_path):
    assert_agrees(measured(tmp_path, {}), linear_model.plant(scenario_of({}).stage))


@pytest.mark.parametrize("sensed", ["motor", "load"])
def test_the_measured_flexible_plant_is_the_model(tmp_path, sensed):
    stage = {
        "flexible_mode_frequency_hz": 400.0,
        "flexible_mode_damping_ratio": 0.05,
        "flexible_mode_mass_ratio": 0.3,
        "encoder_location": sensed,
    }
    result = measured(tmp_path, stage)
    assert_agrees(result, linear_model.plant(scenario_of(stage).stage))
    # The resonance is in the measurement where the physics puts it: collocated,
    # the motor's response dips at the anti-resonance f_r √(1 − r) and peaks at f_r.
    if sensed == "motor":
        f = result.frequencies_hz
        gain = np.abs(result.responses["P"]) * (2 * math.pi * f) ** 2  # flat for a mass
        band = (f > 150) & (f < 800)
        # (to the nearest line: 40 lines over 5-3000 Hz are 18 % apart)
        assert f[band][np.argmin(gain[band])] == pytest.approx(400 * math.sqrt(0.7), rel=0.2)
        assert f[band][np.argmax(gain[band])] == pytest.approx(400, rel=0.2)


@pytest.mark.parametrize("case", ["rigid", "flexible", "flexible+actuator"])
def test_the_measured_loop_and_its_margins_are_the_models(tmp_path, case):
    flexible = case != "rigid"
    stage = {"flexible_mode_frequency_hz": 400.0, "flexible_mode_damping_ratio": 0.05}
    if case == "flexible+actuator":
        stage.update(actuator_delay_samples=1, current_loop_bandwidth_hz=1500.0)
    stage = stage if flexible else {}
    result = measured(tmp_path, stage)
    loop = linear_model.loop(scenario_of(stage))
    good = result.coherence > 0.99
    ratio = result.responses["L"][good] / at(loop, result.frequencies_hz[good])
    assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) < 0.5
    assert np.max(np.abs(np.degrees(np.angle(ratio)))) < 3.0
    # The model's margins, exactly (on a dense grid up to Nyquist), against those
    # read from the measured lines: within 5 %.
    w = 2 * math.pi * np.logspace(0, math.log10(4999.0), 4000)
    gm, pm, sm, w_pc, w_gc, _ = control.stability_margins(control.frd(loop, w))
    m = result.margins
    assert m.phase_margin_deg == pytest.approx(pm, rel=0.05)
    assert m.crossover_hz == pytest.approx(w_gc / (2 * math.pi), rel=0.05)
    assert m.modulus_margin == pytest.approx(sm, rel=0.05)
    if flexible:  # the mode brings the phase through −180°: a finite gain margin
        assert m.gain_margin_db == pytest.approx(20 * math.log10(gm), rel=0.05)
        assert m.gain_crossover_hz == pytest.approx(w_pc / (2 * math.pi), rel=0.05)
    else:
        assert math.isinf(m.gain_margin_db) and math.isinf(gm)


def test_the_margins_are_those_of_the_measured_loop(tmp_path):
    result = measured(tmp_path, {})
    m = result.margins
    # The phase margin is read where |L| crosses 1, and there it is 180° + ∠L.
    loop_at_crossover = np.interp(
        m.crossover_hz, result.frequencies_hz, np.abs(result.responses["L"])
    )
    assert loop_at_crossover == pytest.approx(1.0, rel=0.05)
    assert 0 < m.phase_margin_deg < 90 and m.gain_margin_db > 6
    assert m.modulus_margin == pytest.approx(1 / np.max(np.abs(result.responses["S"])))


def test_a_log_without_an_excitation_is_refused(tmp_path):
    scenario = load_scenario(overrides={"stage": {"duration_s": 0.1}})
    path = tmp_path / "plain.mcap"
    write_simulation_log(
        path, scenario, simulate(scenario.stage, scenario.controller, record_estimates=True)
    )
    with pytest.raises(LogError, match="has no excitation"):
        measure_frf(path)


def test_too_few_steady_periods_are_refused(tmp_path):
    scenario = load_scenario(
        overrides={"stage": {"duration_s": 0.4}, "controller": CONTROLLER}
    )  # two periods: one is the transient
    path = tmp_path / "short.mcap"
    write_simulation_log(
        path, scenario, simulate(scenario.stage, scenario.controller, record_estimates=True)
    )
    with pytest.raises(LogError, match="leaves 1, and a spread needs at least 2"):
        measure_frf(path)


def test_the_command_prints_the_margins_and_refuses_a_plain_log(tmp_path, capsys):
    import json

    from precision_stage_ros.app.cli import main

    scenario = load_scenario(
        overrides={"stage": {**LINEAR_STAGE, "duration_s": 0.6}, "controller": CONTROLLER}
    ).with_mode(ControlMode.FIXED)
    path = tmp_path / "excited.mcap"
    trace = simulate(scenario.stage, scenario.controller, record_estimates=True)
    write_simulation_log(path, scenario, trace)
    assert main(["frf", str(path), "--json", "--csv", str(tmp_path / "lines.csv")]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["periods"] == 2 and result["margins"]["phase_margin_deg"] > 0
    # The analytic model's margins on the same lines, beside the measured ones.
    assert result["model_margins"]["phase_margin_deg"] == pytest.approx(
        result["margins"]["phase_margin_deg"], rel=0.05
    )
    assert main(["frf", str(path), "--plot", str(tmp_path / "frf.png")]) == 0
    assert (tmp_path / "frf.png").stat().st_size > 10_000
    capsys.readouterr()
    assert len(result["lines"]) == len((tmp_path / "lines.csv").read_text().splitlines()) - 1
    plain = load_scenario(overrides={"stage": {"duration_s": 0.1}})
    write_simulation_log(
        tmp_path / "plain.mcap",
        plain,
        simulate(plain.stage, plain.controller, record_estimates=True),
    )
    assert main(["frf", str(tmp_path / "plain.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "has no excitation" in err


def test_the_analytic_model_from_first_principles():
    # At rest the stage is its spring: P(1) = 1/k (and the controller's DC term).
    rigid = scenario_of({})
    assert complex(linear_model.plant(rigid.stage)(1.0)) == pytest.approx(1 / STIFFNESS)
    # Without damping and stiffness, the flexible model's poles are a double one at
    # z = 1 (the free body) and e^((−ζω ± jω√(1−ζ²)) dt) (the mode at f_r).
    free = scenario_of(
        {
            "damping_n_s_per_m": 0.0,
            "stiffness_n_per_m": 0.0,
            "flexible_mode_frequency_hz": 300.0,
            "flexible_mode_damping_ratio": 0.1,
        }
    ).stage
    poles = np.sort_complex(control.poles(linear_model.flexible_plant(free)))
    w = 2 * math.pi * 300.0
    mode = np.exp((-0.1 * w + 1j * w * math.sqrt(1 - 0.01)) * DT_S)
    assert np.min(np.abs(poles - mode)) < 1e-9 and np.min(np.abs(poles - mode.conjugate())) < 1e-9
    assert np.sum(np.abs(poles - 1.0) < 1e-6) == 2


def test_distortion_is_nil_on_a_linear_loop_and_named_on_a_frictional_one(tmp_path):
    from pathlib import Path

    from precision_stage_ros.analysis.frf import format_frf

    linear = measured(tmp_path, {})
    measured_lines = np.isfinite(linear.distortion_db)
    assert measured_lines.sum() >= 10 and np.max(linear.distortion_db[measured_lines]) < -60
    # The example: friction and a periodic reference. Its distortion repeats with the
    # periods, so the coherence stays at 1, but the bins between the lines show it.
    example = Path(__file__).resolve().parents[2] / "config" / "flexible_stage.yaml"
    scenario = load_scenario(example).with_mode(ControlMode.FIXED)
    path = tmp_path / "example.mcap"
    trace = simulate(scenario.stage, scenario.controller, record_estimates=True)
    write_simulation_log(path, scenario, trace)
    result = measure_frf(path)
    assert np.min(result.coherence) > 0.99
    assert np.nanmax(result.distortion_db) > -20
    assert "noise or nonlinear distortion within 20 dB" in format_frf(result)

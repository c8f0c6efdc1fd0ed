"""The frequency response measured in the closed loop agrees with the loop's analytic
sampled model (analysis/linear_model.py: python-control, written from the physics and
the law, not by running the simulation again): within 0.5 dB and 3° at every line
where the coherence is > 0.99, and the margins read from the lines within 5 % of the
model's exact ones (test_margins.py checks those against a model of its own)."""

from __future__ import annotations

import math

import control  # a test requirement (requirements/dev.txt), and frf's extra
import numpy as np
import pytest

from precision_stage_ros.analysis import linear_model
from precision_stage_ros.analysis.frf import measure_frf
from precision_stage_ros.analysis.margins import RationalLoop, exact_margins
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
    "excitation_lines": 120,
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
        # (to the nearest line: 120 log-spaced lines over 5-3000 Hz, on a 5 Hz grid)
        assert f[band][np.argmin(gain[band])] == pytest.approx(400 * math.sqrt(0.7), rel=0.2)
        assert f[band][np.argmax(gain[band])] == pytest.approx(400, rel=0.2)


@pytest.mark.parametrize("case", ["rigid", "flexible", "flexible+actuator", "two modes"])
def test_the_measured_loop_and_its_margins_are_the_models(tmp_path, case):
    flexible = case != "rigid"
    stage: dict[str, object] = {
        "flexible_mode_frequency_hz": 400.0,
        "flexible_mode_damping_ratio": 0.05,
    }
    if case == "flexible+actuator":
        stage.update(actuator_delay_samples=1, current_loop_bandwidth_hz=1500.0)
    if case == "two modes":  # a second load body: the springs solved for both resonances
        stage.update(flexible_modes=[1200.0, 0.05, 0.05])
    stage = stage if flexible else {}
    result = measured(tmp_path, stage)
    loop = linear_model.loop(scenario_of(stage))
    good = result.coherence > 0.99
    ratio = result.responses["L"][good] / at(loop, result.frequencies_hz[good])
    assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) < 0.5
    assert np.max(np.abs(np.degrees(np.angle(ratio)))) < 3.0
    # The model's margins, exact (analysis/margins.py, checked in test_margins.py),
    # against those read from the measured lines: within 5 %, where the lines
    # resolve them, and every figure the lines leave unresolved says why.
    exact = exact_margins(RationalLoop.of(loop))
    m = result.margins
    for name, frequency in (
        ("phase_margin_deg", "gain_crossover_hz"),
        ("gain_margin_db", "phase_crossover_hz"),
        ("sensitivity_peak_db", "sensitivity_peak_hz"),
    ):
        if name in m.unknown:
            assert m.unknown[name].startswith("not resolved: "), m.unknown
            assert math.isnan(getattr(m, name))
            continue
        if math.isinf(getattr(exact, name)):
            assert math.isinf(getattr(m, name))
            continue
        assert getattr(m, name) == pytest.approx(getattr(exact, name), rel=0.05), name
        assert getattr(m, frequency) == pytest.approx(getattr(exact, frequency), rel=0.05)
    # The phase margin is resolved on this grid in each case; the rigid loop has no
    # phase crossover, so no gain margin.
    assert "phase_margin_deg" not in m.unknown, m.unknown
    if not flexible:
        assert math.isinf(m.gain_margin_db) and math.isinf(exact.gain_margin_db)


def test_the_margins_are_those_of_the_measured_loop(tmp_path):
    result = measured(tmp_path, {})
    m = result.margins
    # The phase margin is read where |L| crosses 1, and there it is 180° + ∠L.
    loop_at_crossover = np.interp(
        m.gain_crossover_hz, result.frequencies_hz, np.abs(result.responses["L"])
    )
    assert loop_at_crossover == pytest.approx(1.0, rel=0.05)
    assert 0 < m.phase_margin_deg < 90 and m.gain_margin_db > 6
    assert m.modulus_margin == pytest.approx(
        1 / np.max(np.abs(result.responses["S"][result.trusted]))
    )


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

    from precision_stage_ros.analysis.frf_text import format_frf

    linear = measured(tmp_path, {})
    measured_lines = np.isfinite(linear.distortion_db)
    assert measured_lines.sum() >= 10 and np.max(linear.distortion_db[measured_lines]) < -60
    # The example as shipped: friction and a periodic reference, one realization. Its
    # distortion repeats with the periods, so the coherence stays at 1, but the bins
    # between the lines show it: those lines are not trusted, and no margin is given
    # from lines that do not resolve it (the old grid: nothing between 246 and 428 Hz).
    example = Path(__file__).resolve().parents[2] / "config" / "flexible_stage.yaml"
    scenario = load_scenario(example).with_mode(ControlMode.FIXED)
    path = tmp_path / "example.mcap"
    trace = simulate(scenario.stage, scenario.controller, record_estimates=True)
    write_simulation_log(path, scenario, trace)
    result = measure_frf(path)
    assert np.min(result.coherence) > 0.99
    assert np.nanmax(result.distortion_db) > -20
    assert not result.trusted.all()
    assert any("the bins beside it" in why for why in result.why_untrusted)
    text = format_frf(result)
    assert "tracking reference" in text and "friction not constant" in text
    for name in ("gain_margin_db", "sensitivity_peak_db"):
        assert math.isnan(getattr(result.margins, name))
        assert result.margins.unknown[name].startswith("not resolved: ")


def test_a_ramp_in_y_and_u_is_taken_out_exactly():
    # Synthetic signals: y and u are the same periodic response plus a ramp each (as
    # the spring makes them at constant velocity), d is periodic. The estimate with
    # the ramp's reference must be the periodic one's to rounding.
    from dataclasses import replace

    from precision_stage_ros.analysis.frf import estimate_frf

    ctrl = replace(
        scenario_of({}).controller,
        reference_velocity_m_per_s=0.01,
        excitation_realizations=1,
    )
    n = ctrl.excitation_period_samples
    k = np.arange(6 * n)
    rng = np.random.default_rng(3)
    d = np.tile(rng.standard_normal(n), 6)
    y_periodic = np.tile(rng.standard_normal(n), 6) * 1e-6
    u_periodic = d + np.tile(rng.standard_normal(n), 6)
    plain = estimate_frf(d, u_periodic, y_periodic, replace(ctrl, reference_velocity_m_per_s=0.0))
    ramped = estimate_frf(d, u_periodic + 2e-4 * k - 3.0, y_periodic + 1e-6 * k + 0.02, ctrl)
    # (the ramp leaves out the ripple's bins at v/p: compare the lines both have)
    common, a, b = np.intersect1d(ramped.frequencies_hz, plain.frequencies_hz, return_indices=True)
    assert len(common) >= len(ramped.frequencies_hz) - 1
    for name in ("S", "P", "L", "C"):
        assert np.allclose(ramped.responses[name][a], plain.responses[name][b], rtol=1e-8, atol=0)

"""Which estimates a run identified (issue 27): the verdicts on synthetic regressors
of known rank, and on the benchmark."""

from __future__ import annotations

import json

import numpy as np
import pytest

from precision_stage_ros.analysis.identifiability import InformationSums, assess
from precision_stage_ros.app.cli import main

DT = 1e-4
NAMES = ("a", "b", "c", "d")


def verdicts(y, gains=(1e4, 1e4, 1e4, 1e4), ks=50.0):
    sums = InformationSums(y.shape[1], DT)
    sums.add(y[: len(y) // 2])  # in two windows, as a long log is read
    sums.add(y[len(y) // 2 :])
    result = assess(sums, NAMES, gains, ks, 1e-3, [0.5] * 4, ([0.0] * 4, [1.0] * 4))
    assert result is not None
    return result


def test_an_unexcited_direction_and_a_collinear_one_are_not_identified():
    t = np.arange(20_000) * DT
    s1, s2 = np.sin(2 * np.pi * 3 * t), np.cos(2 * np.pi * 7 * t)
    # Column c is never excited; d is a fixed mix of a and b: rank 2 of 4.
    y = np.column_stack([s1, s2, np.zeros_like(t), 0.3 * s1 - 0.2 * s2])
    got = {e.name: e for e in verdicts(y).estimates}
    assert got["c"].verdict == "not identified" and got["c"].share == 0.0
    assert got["d"].verdict == "not identified" and got["d"].share == pytest.approx(0.0, abs=1e-9)
    # a and b are collinear with d too: none of the three has a direction of its own.
    assert got["a"].share == pytest.approx(0.0, abs=1e-9)


def test_orthogonal_directions_give_the_closed_form_time_constants():
    # Sine and cosine pairs on whole cycles of the run: |y|² is constant (a² + b²), so
    # the normalisation keeps them orthogonal, N is diagonal with N_ii = A_i²/2 / (1 +
    # a² + b²), each share is 1, and c_i = Γ_i N_ii T / k_s.
    t = np.arange(20_000) * DT
    a, b = 1.0, 0.1
    w1, w2 = 2 * np.pi * 3, 2 * np.pi * 7
    y = np.column_stack(
        [a * np.sin(w1 * t), a * np.cos(w1 * t), b * np.sin(w2 * t), b * np.cos(w2 * t)]
    )
    gains = (100.0, 300.0, 1e4, 500.0)
    result = verdicts(y, gains=gains)
    for i, e in enumerate(result.estimates):
        amplitude = a if i < 2 else b
        n_ii = amplitude**2 / 2 / (1 + a**2 + b**2)
        assert e.share == pytest.approx(1.0, abs=1e-9)
        assert e.time_constants == pytest.approx(gains[i] * n_ii * 2.0 / 50.0, rel=1e-9)
    # 100·0.2475·2/50 = 0.99, 2.97, 0.99 and 0.0495: the thresholds 3 and 0.5 say
    assert [e.verdict for e in result.estimates] == [
        "weakly identified",
        "weakly identified",
        "weakly identified",
        "not identified",
    ]
    assert verdicts(y, gains=(1e3, 1e3, 1e5, 1e5)).estimates[0].verdict == "identified"


def test_the_benchmark_does_not_identify_the_mass(tmp_path, capsys):
    # Issue 27: m̂ stays at 0.449 against 0.65, and nothing said the mass direction
    # was never excited. Now analyze says so.
    log = tmp_path / "adaptive.mcap"
    assert main(["simulate", "--mode", "adaptive", "--mcap", str(log)]) == 0
    capsys.readouterr()
    assert main(["analyze", str(log), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)["identifiability"]
    assert result["estimates"]["mass_kg"]["verdict"] == "not identified"
    assert result["estimates"]["stiffness_n_per_m"]["verdict"] == "not identified"
    assert main(["analyze", str(log)]) == 0
    assert "mass_kg: not identified" in capsys.readouterr().out


def test_the_identification_scenario_identifies_every_estimate_to_2_percent(tmp_path):
    # config/identification.yaml: a reference rich enough, within the limits (issue 27).
    from precision_stage_ros.analysis.report import analyze
    from precision_stage_ros.evaluate.simulation import simulate
    from precision_stage_ros.io.offline_log import write_simulation_log
    from precision_stage_ros.model.conditioning import check_reference
    from precision_stage_ros.params.config import load_scenario

    repo = __import__("pathlib").Path(__file__).resolve().parents[2]
    scenario = load_scenario(repo / "config" / "identification.yaml")
    assert check_reference(scenario.stage, scenario.controller)[1] == []
    trace = simulate(scenario.stage, scenario.controller, record_estimates=True)
    log = tmp_path / "identification.mcap"
    write_simulation_log(log, scenario, trace)
    result = analyze(log)
    truth = dict(zip(scenario.controller.estimate_names, scenario.stage.true_estimates()))
    for name, value in result.estimates.items():
        assert value == pytest.approx(truth[name], rel=0.02), name
    assert result.identifiability is not None
    assert {e.verdict for e in result.identifiability.estimates} == {"identified"}


def test_the_live_excitation_is_the_decimated_information_matrix():
    # The controller's /diagnostics figure, against N formed here from every 10th
    # sample's regressor (Y written out from the law's definitions, not its code).
    from precision_stage_ros.analysis.identifiability import LiveExcitation
    from precision_stage_ros.evaluate.simulation import simulate
    from precision_stage_ros.params.config import load_scenario
    from precision_stage_ros.params.modes import ControlMode

    s = load_scenario().with_mode(ControlMode.ADAPTIVE)
    trace = simulate(s.stage, s.controller)
    c = trace.columns
    live = LiveExcitation(s.controller)
    for k, (e, vhat, qd) in enumerate(zip(c["e"], c["vhat"], c["ref"])):
        live.add(k, e, vhat, qd)
    ctrl, lam = s.controller, s.controller.lambda_per_s
    t = np.arange(len(c["e"])) * ctrl.dt_s
    w = 2 * np.pi * np.array(ctrl.reference_frequencies_hz)[:, None]
    a = np.array(ctrl.reference_amplitudes_m)[:, None]
    vd = (a * w * np.cos(w * t)).sum(0)
    ad = (-a * w * w * np.sin(w * t)).sum(0)
    e, vhat = np.array(c["e"]), np.array(c["vhat"])
    qm = e + np.array(c["ref"])
    phase = 2 * np.pi * qm / ctrl.ripple_pitch_m
    y = np.column_stack(
        [
            ad - lam * (vhat - vd),
            vd - lam * e,
            qm,
            np.tanh(vhat / ctrl.friction_velocity_scale_m_per_s),
            np.sin(phase),
            np.cos(phase),
        ]
    )[::10]
    least = []
    for start in range(0, len(y) - 499, 500):
        part = y[start : start + 500]
        n = (part / (1 + np.sum(part * part, axis=1))[:, None]).T @ part / 500
        least.append(np.linalg.eigvalsh(n)[0])
    assert live.least == pytest.approx(min(least), rel=1e-6)
    assert live.last_window == pytest.approx(least[-1], rel=1e-6)
    assert live.least < 1e-9  # the benchmark leaves a direction unexcited

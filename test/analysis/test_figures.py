"""One truth for every figure: ``simulate``, ``benchmark``'s reading of its log,
``check`` and ``replay`` give what ``analyze`` gives, and each equals a recomputation
written here from the stage's truth and the reference's closed form.

The hard case is a run whose supervisor rejects samples (a stage far lighter than the
controller's bounds: 3,019 of the 18,000 settled samples): the measured error has no
value there, so a figure over the measured error alone flatters the run.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from precision_stage_ros.analysis.figures import figures_of
from precision_stage_ros.analysis.report import analyze
from precision_stage_ros.app.cli import main
from precision_stage_ros.io.mcap_log import read_log
from precision_stage_ros.params.config import load_scenario

LIGHT = ["--set", "stage.mass_kg=0.001"]
SETTLING_S = 0.2


@pytest.fixture(scope="module")
def light_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("figures") / "light.mcap"
    assert main(["simulate", "--mode", "adaptive", *LIGHT, "--mcap", str(path)]) == 0
    return path


def closed_form_true_error(path) -> tuple[float, float, int]:
    """x_k − Σ A sin(2π f t_k) over the settled samples, from stage/state alone."""
    run = read_log(path)
    state = run.joint_states("/stage/state")
    scenario = load_scenario(overrides={"stage": {"mass_kg": 0.001}})
    ctrl = scenario.controller
    t_s = np.rint(state.stamp_ns * ctrl.sample_rate_hz / 1e9) / ctrl.sample_rate_hz
    q_d = sum(
        a * np.sin(2 * math.pi * f * t_s)
        for a, f in zip(ctrl.reference_amplitudes_m, ctrl.reference_frequencies_hz)
    )
    e = (state.position[:, 0] - q_d)[t_s >= SETTLING_S]
    return 1e6 * float(np.sqrt(np.mean(e**2))), 1e6 * float(np.abs(e).max()), e.size


def test_simulate_says_what_it_rejected_and_gives_the_true_error(capsys, light_log):
    assert main(["simulate", "--mode", "adaptive", *LIGHT, "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)["adaptive"]
    rms_um, peak_um, settled = closed_form_true_error(light_log)
    assert figures["impaired"] is True
    assert figures["rejected_samples"] == 3019
    assert figures["true_error_samples"] == settled == 18_000
    assert figures["measured_error_samples"] == settled - 3019
    assert figures["true_rms_error_um"] == pytest.approx(rms_um, rel=1e-9)
    assert figures["true_peak_error_um"] == pytest.approx(peak_um, rel=1e-9)
    assert round(figures["true_rms_error_um"], 2) == 550.63
    # The lesson's measured figure stays what it is, under both of its names.
    assert figures["rms_error_um"] == figures["measured_rms_error_um"]
    assert figures["rms_error_um"] < figures["true_rms_error_um"]

    assert main(["simulate", "--mode", "adaptive", *LIGHT]) == 0
    text = capsys.readouterr().out
    assert "WARNING: impaired run (3019 rejected)" in text
    assert "true error: RMS  550.631 um" in text


def test_the_log_gives_the_same_figures_as_the_run(capsys, light_log):
    assert main(["simulate", "--mode", "adaptive", *LIGHT, "--json"]) == 0
    simulated = json.loads(capsys.readouterr().out)["adaptive"]
    logged = figures_of(analyze(light_log, settling_time_s=SETTLING_S)).as_dict()
    for key in (
        "rms_error_um",
        "peak_error_um",
        "true_rms_error_um",
        "true_peak_error_um",
        "true_error_samples",
        "measured_error_samples",
        "rejected_samples",
        "impaired",
    ):
        assert logged[key] == pytest.approx(simulated[key], rel=1e-12), key


def test_benchmark_reads_its_figures_by_analyze(light_log):
    from precision_stage_ros.app.pipeline import read_result

    _run, figures = read_result(light_log, expected_samples=20_000)
    assert figures == figures_of(analyze(light_log))
    assert figures.impaired and figures.rejected_samples == 3019


def test_check_judges_the_true_error_and_names_the_measured_one(capsys, tmp_path, light_log):
    rms_um, peak_um, _ = closed_form_true_error(light_log)
    measured = analyze(light_log).rms_error_um
    spec = tmp_path / "spec.yaml"
    # Between the two: the measured figure passes it, the true one does not.
    limit = (measured + rms_um) / 2
    spec.write_text(f"limits:\n  rms_error_um: {limit}\n  measured_rms_error_um: {limit}\n")
    assert main(["check", str(light_log), "--spec", str(spec), "--json"]) == 1
    verdicts = {c["metric"]: c for c in json.loads(capsys.readouterr().out)["criteria"]}
    assert verdicts["rms_error_um"]["value"] == pytest.approx(rms_um, rel=1e-9)
    assert not verdicts["rms_error_um"]["passed"]
    assert verdicts["measured_rms_error_um"]["value"] == pytest.approx(measured, rel=1e-12)
    assert verdicts["measured_rms_error_um"]["passed"]


def test_replay_reports_the_logged_truth(capsys, light_log):
    rms_um, _, _ = closed_form_true_error(light_log)
    argv = ["replay", str(light_log), "--set", "controller.ks_n_s_per_m=56.0"]
    assert main([*argv, "--json"]) == 0
    logged = json.loads(capsys.readouterr().out)["logged"]
    assert logged["true_rms_error_um"] == pytest.approx(rms_um, rel=1e-9)
    assert logged["impaired"] is True and logged["rejected_samples"] == 3019
    assert main(argv) == 0
    assert "logged: WARNING: impaired run (3019 rejected)" in capsys.readouterr().out


def test_a_sweep_row_of_the_light_stage_is_its_true_error(capsys, tmp_path, light_log):
    """The sweep's row of the same scenario (run by simulate's objects, the supervisor
    being needed) judges the same truth: the closed form's, not the measured error."""
    import csv

    rms_um, peak_um, _ = closed_form_true_error(light_log)
    out = tmp_path / "sweep"
    argv = ["sweep", "--vary", "stage.mass_kg=0.001,0.65", "--out", str(out), "--no-plot"]
    assert main([*argv, "--workers", "1"]) == 0
    capsys.readouterr()
    with open(out / "scenarios.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    (row,) = [r for r in rows if r["mode"] == "adaptive" and r["stage.mass_kg"] == "0.001"]
    assert float(row["rms_error_um"]) == pytest.approx(rms_um, rel=1e-9)
    assert float(row["peak_error_um"]) == pytest.approx(peak_um, rel=1e-9)
    assert float(row["measured_rms_error_um"]) == pytest.approx(
        analyze(light_log).rms_error_um, rel=1e-12
    )
    assert row["supervised"] == "1"

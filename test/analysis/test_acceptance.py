"""Acceptance figures from first principles, the file's checks, and `check` end to end."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from precision_stage_ros.analysis.acceptance import (
    Options,
    moving_rms,
    read_spec,
    run_figures,
    settling_time,
)
from precision_stage_ros.app.cli import main
from precision_stage_ros.errors import ConfigError
from precision_stage_ros.params.config import load_scenario

SPEC = Path(__file__).resolve().parents[2] / "config" / "acceptance.yaml"
DT = 1e-4


def test_settling_time_of_an_exponential_decay():
    # e = A exp(−t/τ) is inside the band b from t = τ ln(A/b) on.
    t = np.arange(20_000) * DT
    amplitude, tau, band = 100e-6, 0.05, 10e-6
    expected = tau * math.log(amplitude / band)
    assert settling_time(t, amplitude * np.exp(-t / tau), band) == pytest.approx(expected, abs=DT)


def test_settling_time_never_and_at_once():
    t = np.arange(100) * DT
    assert settling_time(t, np.full(100, 1e-6), 2e-6) == 0.0
    e = np.zeros(100)
    e[-1] = 1.0
    assert settling_time(t, e, 1e-6) == math.inf
    e = np.zeros(100)
    e[40] = math.nan  # a rejected sample has no error: it counts as outside
    assert settling_time(t, e, 1e-6) == pytest.approx(41 * DT)


def test_rms_force_over_a_moving_window():
    # A sine of amplitude A has RMS A/√2 over whole periods; a burst of F for one
    # window in an otherwise idle run has RMS F over that window.
    t = np.arange(10_000) * DT
    assert moving_rms(2.0 * np.sin(2 * math.pi * 50.0 * t), 200) == pytest.approx(
        2.0 / math.sqrt(2.0), rel=1e-9
    )
    burst = np.zeros(10_000)
    burst[3000:4000] = 3.0
    assert moving_rms(burst, 1000) == pytest.approx(3.0, rel=1e-12)
    assert moving_rms(burst, 2000) == pytest.approx(3.0 / math.sqrt(2.0), rel=1e-12)
    # A window longer than the run is not measured (it passed with the run's own RMS).
    assert math.isnan(moving_rms(burst, 10_001))
    assert moving_rms(burst, 10_000) == pytest.approx(3.0 / math.sqrt(10.0), rel=1e-12)


def test_lines_and_pinned_estimates():
    scenario = load_scenario()
    stage, ctrl = scenario.stage, scenario.controller
    t = np.arange(stage.samples) * DT
    f_d = stage.disturbance_frequency_hz
    e = 3e-6 * np.sin(2 * math.pi * f_d * t + 0.3)
    final = list(ctrl.initial_estimates)
    final[0] = ctrl.lower_bounds[0]
    figures = run_figures(
        time_s=t,
        error_m=e,
        force_n=np.zeros_like(t),
        saturated=np.zeros(t.size, dtype=bool),
        measured_m=None,
        final_estimates=final,
        stage=stage,
        ctrl=ctrl,
    )
    assert figures["line_disturbance_um"] == pytest.approx(3.0, rel=1e-9)
    # The other lines see only the disturbance's leakage over 1.8 s.
    assert figures["line_reference_1_um"] < 0.02 and figures["line_reference_2_um"] < 0.02
    assert figures["pinned_estimates"] == 1.0
    assert figures["rms_error_um"] == pytest.approx(
        1e6 * math.sqrt(np.mean(e[t >= 0.2] ** 2)), rel=1e-12
    )
    assert "line_ripple_um" not in figures


def test_the_ripple_line_from_the_encoder_phase():
    # Over whole pitches, e = a sin(2π q / p) is a ripple line of amplitude a.
    scenario = load_scenario()
    ctrl = scenario.controller
    q = np.linspace(0.0, 5 * ctrl.ripple_pitch_m, 5000)
    e = 2e-6 * np.sin(2 * math.pi * q / ctrl.ripple_pitch_m)
    t = np.arange(q.size) * DT + 0.2
    figures = run_figures(
        time_s=t,
        error_m=e,
        force_n=np.zeros_like(t),
        saturated=np.zeros(t.size, dtype=bool),
        measured_m=q,
        final_estimates=ctrl.initial_estimates,
        stage=scenario.stage,
        ctrl=ctrl,
    )
    assert figures["line_ripple_um"] == pytest.approx(2.0, rel=1e-6)


@pytest.mark.parametrize(
    "text, needle",
    [
        ("limits: {rms_error: 1}", "unknown metric 'rms_error'"),
        ("limits: {rms_error_um: fast}", "limits.rms_error_um must be a finite number"),
        ("limits: {}", "'limits' must be a mapping"),
        ("band: 3\nlimits: {rms_error_um: 1}", "unknown key 'band'"),
        ("settling_band_um: 0\nlimits: {rms_error_um: 1}", "must be > 0"),
        ("[1, 2]", "is not a mapping"),
        # Issue 25: the last of the two won, silently.
        (
            "limits:\n  rms_error_um: 10.0\n  rms_error_um: 100.0\n",
            "at line 3: key 'rms_error_um' is given twice",
        ),
    ],
)
def test_bad_acceptance_files_are_named(tmp_path, text, needle):
    path = tmp_path / "a.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(")):
        read_spec(path)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    out = tmp_path_factory.mktemp("acceptance")
    assert main(["simulate", "--mcap", str(out / "run.mcap")]) == 0
    assert (
        main(
            [
                "simulate",
                "--mode",
                "adaptive",
                "--set",
                "controller.force_limit_n=1.0",
                # Saturated on purpose: beyond the force budget, so allowed explicitly.
                "--allow-infeasible-reference",
                "--mcap",
                str(out / "clipped.mcap"),
            ]
        )
        == 0
    )
    return out


def check(capsys, *argv):
    code = main(["check", *map(str, argv), "--json"])
    captured = capsys.readouterr()
    return code, (json.loads(captured.out) if captured.out else None), captured.err


def verdicts(report):
    return {c["metric"]: c["passed"] for c in report["criteria"]}


def test_the_shipped_file_passes_adaptive_and_fails_fixed(capsys, logs):
    code, report, _ = check(capsys, logs / "run-adaptive.mcap", "--spec", SPEC)
    assert code == 0 and report["passed"] and all(verdicts(report).values())
    code, report, _ = check(capsys, logs / "run-fixed.mcap", "--spec", SPEC)
    failed = {m for m, ok in verdicts(report).items() if not ok}
    assert code == 1 and not report["passed"]
    assert {"rms_error_um", "peak_error_um", "settling_time_s"} <= failed


def test_a_clipped_run_fails_on_saturation_and_says_why(capsys, logs):
    # The force limit (1 N) is below what the reference needs: the run saturates,
    # and the figures the file limits say so (not only the error).
    code, report, _ = check(capsys, logs / "clipped.mcap", "--spec", SPEC)
    values = {c["metric"]: c["value"] for c in report["criteria"]}
    assert code == 1
    assert values["saturation_duty"] > 0 and values["max_force_n"] == pytest.approx(1.0)
    assert not verdicts(report)["saturation_duty"]


def test_a_log_cut_short_is_not_accepted(capsys, logs, tmp_path):
    data = (logs / "run-adaptive.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.7)])
    code, report, _ = check(capsys, cut, "--spec", SPEC)
    assert code == 1 and report["cut_short"] and not verdicts(report)["cut_short"]


def test_a_line_the_scenario_has_not_is_a_mistake(capsys, logs, tmp_path):
    spec = tmp_path / "a.yaml"
    spec.write_text("limits: {line_reference_3_um: 1.0}")
    code, report, err = check(capsys, logs / "run-adaptive.mcap", "--spec", spec)
    assert code == 2 and report is None
    assert err.startswith("error: ") and "'line_reference_3_um' is not a line" in err


def test_analyze_shows_settling_time_and_rms_force(capsys, logs):
    assert main(["analyze", str(logs / "run-fixed.mcap"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    figures = report["acceptance_figures"]
    assert report["band_settling_time_s"] == figures["settling_time_s"] > 0.5
    assert 0 < report["rms_force_n"] <= report["max_force_n"]


def test_options_move_the_figures():
    scenario = load_scenario()
    t = np.arange(1000) * DT
    e = 50e-6 * np.exp(-t / 0.01)
    common = dict(
        time_s=t,
        error_m=e,
        force_n=np.ones_like(t),
        saturated=np.zeros(t.size, dtype=bool),
        measured_m=None,
        final_estimates=scenario.controller.initial_estimates,
        stage=replace(scenario.stage, duration_s=0.1),
        ctrl=scenario.controller,
    )
    wide = run_figures(**common, options=Options(window_start_s=0.0, settling_band_um=40.0))
    narrow = run_figures(**common, options=Options(window_start_s=0.0, settling_band_um=5.0))
    assert wide["settling_time_s"] < narrow["settling_time_s"]

"""``precision-stage simulate``: output formats and one-line errors for bad input."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import textwrap

import pytest

from precision_stage_ros.app.cli import main
from precision_stage_ros.model.metrics import format_metrics_line
from precision_stage_ros.params.modes import ControlMode


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_default_prints_the_reference_table(capsys, reference_data):
    code, out, err = run(capsys, "simulate")
    assert code == 0 and err == ""
    lines = out.splitlines()
    for line, mode in zip(lines, ("fixed", "adaptive")):
        ref = reference_data[mode]
        assert line == (
            f"{mode.capitalize():>8s}: RMS error = {ref['rms_error_um']:8.3f} um, "
            f"peak error = {ref['peak_error_um']:8.3f} um, "
            f"max |u| = {ref['max_force_n']:6.3f} N"
        )
    assert lines[2].startswith("Final adaptive parameter estimate: [ 4.39719987e-01")


def test_json_shape_and_values(capsys, reference_data):
    code, out, _ = run(capsys, "simulate", "--json")
    assert code == 0
    doc = json.loads(out)
    assert set(doc) == {"fixed", "adaptive"}
    for mode, part in doc.items():
        assert set(part) == {
            "rms_error_um",
            "peak_error_um",
            "max_force_n",
            "saturated_samples",
            "samples",
            "final_estimates",
            # analysis/figures.py: the measured figures under their own names too, the
            # true error, and what the measured one leaves out.
            "measured_rms_error_um",
            "measured_peak_error_um",
            "true_rms_error_um",
            "true_peak_error_um",
            "true_error_samples",
            "measured_error_samples",
            "impaired",
            "faulted_samples",
            "rejected_samples",
            "missed_samples",
            "unanswered_samples",
        }
        for key in ("rms_error_um", "peak_error_um", "max_force_n"):
            assert part[key] == pytest.approx(reference_data[mode][key], abs=5e-4)
        assert part["samples"] == 20_000
        assert part["impaired"] is False and part["true_error_samples"] == 18_000
        # The true error of a clean run differs from the measured one by the encoder's
        # quantisation and noise alone (10 nm steps, nanometre noise).
        assert abs(part["true_rms_error_um"] - part["rms_error_um"]) < 1e-3
        assert abs(part["true_peak_error_um"] - part["peak_error_um"]) < 0.02
    assert list(doc["adaptive"]["final_estimates"].values()) == pytest.approx(
        reference_data["final_adaptive_estimates"], rel=1e-6
    )


def test_single_mode_and_csv(capsys, tmp_path):
    path = tmp_path / "run.csv"
    code, out, _ = run(capsys, "simulate", "--mode", "fixed", "--csv", str(path))
    lines = out.splitlines()
    assert code == 0 and len(lines) == 2 and lines[0].startswith("   Fixed: RMS error =")
    assert lines[1].startswith("   Fixed: true error: RMS")
    with path.open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 20_000
    assert {r["mode"] for r in rows} == {"fixed"}
    assert float(rows[-1]["time_s"]) == pytest.approx(1.9999)
    assert "estimate_mass_kg" in rows[0]


def _params(tmp_path, stage="", controller=""):
    path = tmp_path / "p.yaml"
    text = "stage:\n  ros__parameters:\n"
    text += textwrap.indent(stage or "duration_s: 0.01\n", "    ")
    text += "controller:\n  ros__parameters:\n"
    text += textwrap.indent(controller or "mode: adaptive\n", "    ")
    path.write_text(text)
    return path


def test_partial_params_file_overrides_defaults(capsys, tmp_path):
    code, out, _ = run(
        capsys, "simulate", "--json", "--mode", "adaptive", "--params-file", str(_params(tmp_path))
    )
    assert code == 0
    assert json.loads(out)["adaptive"]["samples"] == 100


@pytest.mark.parametrize(
    ("stage", "controller", "needles"),
    [
        ("mass_kg: -0.65\n", "", ["mass_kg", "-0.65"]),
        ("mas_kg: 0.65\n", "", ["unknown parameter", "mas_kg"]),
        ("", "initial_estimates: [0.45, 10.0, 180.0]\n", ["initial_estimates", "3 elements"]),
        ("", "lower_bounds: [0.2, 0.0, 50.0, 0.0, -1.0, 2.0]\n", ["lower_bounds", "2.0"]),
        ("", "mode: turbo\n", ["mode", "turbo"]),
        ("", "force_limit_n: 0.0\n", ["force_limit_n", "0.0"]),
        ("", "lambda_per_s: .nan\n", ["lambda_per_s", "nan"]),
        ("", "ks_n_s_per_m: fast\n", ["ks_n_s_per_m", "fast"]),
    ],
    ids=[
        "negative-mass",
        "unknown-name",
        "array-length",
        "lower-above-upper",
        "bad-mode",
        "zero-force-limit",
        "non-finite",
        "wrong-type",
    ],
)
def test_bad_values_are_one_line_errors(capsys, tmp_path, stage, controller, needles):
    path = _params(tmp_path, stage, controller)
    code, out, err = run(capsys, "simulate", "--params-file", str(path))
    assert code == 2 and out == ""
    assert err.startswith("error: ") and err.count("\n") == 1
    for needle in needles:
        assert needle in err


def test_missing_file(capsys, tmp_path):
    code, _, err = run(capsys, "simulate", "--params-file", str(tmp_path / "nope.yaml"))
    assert code == 2 and "does not exist" in err and "nope.yaml" in err


@pytest.mark.parametrize(
    "text",
    [
        "stage: [unclosed\n",
        "stage:\n  ros__parameters: {a: 1\n",
        "- just a list\n",
        "stage:\n  parameters: {}\n",
        "stagee:\n  ros__parameters: {}\n",
    ],
    ids=["yaml", "yaml-flow", "not-a-mapping", "no-ros-parameters", "unknown-node"],
)
def test_malformed_file(capsys, tmp_path, text):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    code, _, err = run(capsys, "simulate", "--params-file", str(path))
    assert code == 2 and err.startswith("error: ") and err.count("\n") == 1
    assert "bad.yaml" in err


def test_console_script_has_no_traceback(tmp_path):
    path = _params(tmp_path, "mass_kg: -1.0\n")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "precision_stage_ros.app.cli",
            "simulate",
            "--params-file",
            str(path),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().startswith("error: mass_kg")


def test_format_matches_reference_program():
    from precision_stage_ros.model.metrics import TrackingMetrics

    m = TrackingMetrics(
        rms_error_um=6.55, peak_error_um=22.414, max_force_n=2.124, saturated_samples=0, samples=1
    )
    assert (
        format_metrics_line(ControlMode.ADAPTIVE.value.capitalize(), m)
        == "Adaptive: RMS error =    6.550 um, peak error =   22.414 um, max |u| =  2.124 N"
    )


def test_unwritable_csv_is_a_one_line_error(capsys, tmp_path):
    code, _, err = run(
        capsys, "simulate", "--mode", "fixed", "--csv", str(tmp_path / "missing" / "run.csv")
    )
    assert code == 2 and err.startswith("error: cannot write CSV") and err.count("\n") == 1


@pytest.mark.parametrize("value", ["-1", "nan", "inf", "soon"])
@pytest.mark.parametrize("command", ["simulate", "benchmark", "analyze", "compare", "replay"])
def test_settling_time_must_be_a_time(capsys, command, value):
    argv = [command] + (["x.mcap"] if command in ("analyze", "compare", "replay") else [])
    with pytest.raises(SystemExit) as exc:
        main(argv + ["--settling-time", value])
    assert exc.value.code == 2
    assert f"--settling-time: value {value!r}" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["simulate", "benchmark"])
def test_settling_time_after_the_run_is_refused_before_it_starts(capsys, tmp_path, command):
    # benchmark would start three ROS processes per mode; it must refuse first.
    code, out, err = run(
        capsys,
        command,
        "--settling-time",
        "2.5",
        *(["--output-dir", str(tmp_path / "logs")] if command == "benchmark" else []),
    )
    assert code == 2 and out == ""
    assert err == (
        "error: settling time: value 2.5 s is after the last sample of the "
        "scenario (2 s) (1.9999 s), so no sample is settled\n"
    )


def test_a_run_shorter_than_the_default_settling_time_is_measured_as_nothing(capsys, tmp_path):
    code, out, err = run(
        capsys, "simulate", "--json", "--mode", "adaptive", "--params-file", str(_params(tmp_path))
    )
    assert code == 0
    # Not measured is null: standard JSON, which has no NaN.
    doc = json.loads(out, parse_constant=lambda token: pytest.fail(f"{token} in JSON"))
    assert doc["adaptive"]["rms_error_um"] is None
    assert doc["adaptive"]["peak_error_um"] is None
    assert math.isfinite(doc["adaptive"]["max_force_n"])
    assert err.startswith(
        "note: the scenario (0.01 s) ends at 0.0099 s, before the default settling time 0.2 s"
    )
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize(
    ("stage_key", "controller_key"),
    [
        ("stage", "controller"),
        ("/stage", "/controller"),
        ("/axis1/stage", "/axis1/controller"),
        ("axis1/stage", "/**/controller"),
        ("/**/stage", "/*/controller"),
    ],
)
def test_node_keys_as_rcl_reads_them(capsys, tmp_path, stage_key, controller_key):
    """A params file written for nodes in a namespace is the same scenario."""
    from precision_stage_ros.params.config import load_scenario

    path = tmp_path / "ns.yaml"
    path.write_text(
        f"{stage_key}:\n  ros__parameters:\n    duration_s: 0.5\n"
        f"{controller_key}:\n  ros__parameters:\n    ks_n_s_per_m: 60.0\n"
    )
    scenario = load_scenario(path)
    assert scenario.stage.duration_s == 0.5 and scenario.controller.ks_n_s_per_m == 60.0


def test_nodes_in_two_namespaces_are_refused(capsys, tmp_path):
    path = tmp_path / "two.yaml"
    path.write_text(
        "/a/stage:\n  ros__parameters: {duration_s: 0.5}\n"
        "/b/controller:\n  ros__parameters: {ks_n_s_per_m: 60.0}\n"
    )
    code, out, err = run(capsys, "simulate", "--params-file", str(path))
    assert code == 2 and out == ""
    assert "several namespaces ('/a/stage', '/b/controller')" in err


def test_the_command_alone_needs_no_numpy_and_prints_what_numpy_would(capsys, reference_data):
    """The whole ``simulate --mode both`` process: the reference table, the final
    estimates as the lesson prints them (numpy's array text), and numpy never imported
    (a quarter of the command's start-up; the modes may run on two cores)."""
    script = textwrap.dedent(
        """
        import sys
        from precision_stage_ros.app.cli import main
        code = main(["simulate", "--mode", "both"])
        print("numpy imported:", "numpy" in sys.modules)
        sys.exit(code)
        """
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[-1] == "numpy imported: False"
    code, out, _ = run(capsys, "simulate", "--json")
    adaptive = json.loads(out)["adaptive"]
    for line, mode in zip(lines, ("fixed", "adaptive")):
        assert f"RMS error = {reference_data[mode]['rms_error_um']:8.3f} um" in line
    import numpy as np

    expected = np.array(list(adaptive["final_estimates"].values()))
    assert "\n".join(lines[2:-3]) == f"Final adaptive parameter estimate: {expected}"
    assert [line.split(":")[0].strip() for line in lines[-3:-1]] == ["Fixed", "Adaptive"]
    assert all("true error: RMS" in line for line in lines[-3:-1])


def test_both_modes_record_the_same_files_on_one_core_or_two(capsys, tmp_path, monkeypatch):
    from precision_stage_ros.app import forked

    params = _params(tmp_path, stage="duration_s: 0.3\n")
    monkeypatch.setattr(forked, "other_python_threads", lambda: 0)
    for cpus in (1, 2):  # one after the other here, then the fixed mode in a child
        monkeypatch.setattr(forked, "usable_cpus", lambda cpus=cpus: cpus)
        out_dir = tmp_path / str(cpus)
        out_dir.mkdir()
        code, out, _ = run(
            capsys,
            *("simulate", "--mode", "both", "--params-file", str(params)),
            *("--csv", str(out_dir / "run.csv"), "--mcap", str(out_dir / "run.mcap")),
        )
        assert code == 0
        (out_dir / "table.txt").write_text(out)
    for name in ("table.txt", "run.csv", "run-fixed.mcap", "run-adaptive.mcap"):
        assert (tmp_path / "2" / name).read_bytes() == (tmp_path / "1" / name).read_bytes(), name

"""commission: the lesson's sequence, offline, stopping at the first gate that fails
(issue 27, point 4)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from precision_stage_ros.app.cli import main

REPO = Path(__file__).resolve().parents[2]
SPEC = str(REPO / "config" / "acceptance.yaml")


def test_the_benchmark_passes_every_gate_and_the_report_says_why(tmp_path, capsys):
    out = tmp_path / "com"
    assert main(["commission", "--spec", SPEC, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert [line.split()[2] for line in text.splitlines()[:5]] == [
        "fixed",
        "low-gain",
        "estimates",
        "full-gain",
        "envelope",
    ]
    assert text.count("PASS") == 5
    report = json.loads((out / "report.json").read_text())
    assert report["passed"] and [g["verdict"] for g in report["gates"]] == ["PASS"] * 5
    estimates = report["gates"][2]["figures"]["identifiability"]["estimates"]
    assert estimates["mass_kg"]["verdict"] == "not identified"  # and the report says so
    assert "mass_kg: not identified" in (out / "report.md").read_text()
    # Every gate says how to reproduce it, with the log it wrote.
    for gate in report["gates"]:
        assert gate["commands"] and all("precision-stage" in c for c in gate["commands"])
    assert (out / "4-full-gain.mcap").is_file()
    envelope = report["gates"][4]["figures"]["stages"]
    assert [s["share"] for s in envelope] == [0.05, 0.1, 0.2]
    assert all(s["failed"] == 0 and s["corners"] == 4 for s in envelope)


def test_a_bad_stage_stops_at_the_first_gate_with_the_margin(tmp_path, capsys):
    # A 120 Hz mode, ζ 0.005, the encoder on the load: the fixed loop is unstable.
    sets = [
        "stage.flexible_mode_frequency_hz=120.0",
        "stage.flexible_mode_damping_ratio=0.005",
        "stage.flexible_mode_mass_ratio=0.3",
        "stage.encoder_location=load",
    ]
    argv = ["commission", "--spec", SPEC, "--out", str(tmp_path / "bad")]
    for item in sets:
        argv += ["--set", item]
    assert main(argv) == 1
    captured = capsys.readouterr()
    assert "stopped at gate 1 (fixed)" in captured.err
    first = captured.out.splitlines()[0]
    assert "FAIL" in first and "unstable: a closed-loop pole at |z| =" in first
    report = json.loads((tmp_path / "bad" / "report.json").read_text())
    assert [g["verdict"] for g in report["gates"]] == ["FAIL"] + ["not run"] * 4


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--gates", "fixed,warp"], "--gates: unknown gate 'warp'"),
        (["--steps", "0"], "--steps: value 0 must be at least 1"),
        (["--low-gain-scale", "1.5"], "--low-gain-scale"),
        (["--widen", "stage.nope"], "unknown parameter 'nope'"),
    ],
)
def test_bad_input_is_one_error_line(tmp_path, capsys, extra, needle):
    assert main(["commission", "--spec", SPEC, "--out", str(tmp_path / "x"), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and needle in err, err


def test_a_report_is_not_replaced_without_overwrite(tmp_path, capsys):
    out = tmp_path / "com"
    out.mkdir()
    (out / "report.json").write_text("{}")
    assert main(["commission", "--spec", SPEC, "--out", str(out), "--gates", "fixed"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --out:") and "--overwrite" in err
    assert (out / "report.json").read_text() == "{}"

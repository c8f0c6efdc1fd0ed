"""`precision-stage sweep` end to end: its rows are the single runs' figures, its worst
case re-runs, its passes are check's, a cluster gives the same table, Ctrl-C keeps
what finished, and bad input stops it before any work."""

from __future__ import annotations

import csv
import json
import os
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from precision_stage_ros.app.cli import main

REPO = Path(__file__).resolve().parents[2]
SPEC = REPO / "config" / "acceptance.yaml"
SHORT = ["--set", "stage.duration_s=0.5"]


def sweep(tmp_path, *argv, out="out"):
    code = main(["sweep", *argv, "--out", str(tmp_path / out), "--no-plot", "--workers", "1"])
    return code, tmp_path / out


def table(out: Path) -> list[dict[str, str]]:
    with open(out / "scenarios.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def simulate_json(capsys, *argv):
    assert main(["simulate", "--json", *argv]) == 0
    return json.loads(capsys.readouterr().out)


def test_each_row_is_its_single_run_and_the_worst_case_reruns(tmp_path, capsys):
    code, out = sweep(
        tmp_path,
        *SHORT,
        "--vary",
        "stage.mass_kg=0.45:0.95:3",
        "--vary",
        "controller.ks_n_s_per_m=30,80",
    )
    capsys.readouterr()
    assert code == 0
    rows = table(out)
    assert len(rows) == 12 and {r["mode"] for r in rows} == {"fixed", "adaptive"}
    for row in rows[:4]:
        single = simulate_json(
            capsys,
            *SHORT,
            "--mode",
            row["mode"],
            "--set",
            f"stage.mass_kg={row['stage.mass_kg']}",
            "--set",
            f"controller.ks_n_s_per_m={row['controller.ks_n_s_per_m']}",
        )[row["mode"]]
        # A row holds the acceptance figures: the judged error is the true one
        # (analysis/figures.py); the measured one, simulate's table, is beside it.
        assert float(row["rms_error_um"]) == single["true_rms_error_um"]
        assert float(row["measured_rms_error_um"]) == single["rms_error_um"]
        assert float(row["max_force_n"]) == single["max_force_n"]
    summary = json.loads((out / "summary.json").read_text())
    for mode in ("fixed", "adaptive"):
        worst = summary["modes"][mode]["worst"]
        words = shlex.split(worst["command"])
        assert words[:2] == ["precision-stage", "simulate"]
        rerun = simulate_json(capsys, *words[2:])[mode]
        assert rerun["true_rms_error_um"] == worst["figures"]["rms_error_um"]
        assert worst["figures"]["rms_error_um"] == max(
            float(r["rms_error_um"]) for r in rows if r["mode"] == mode
        )
    improvement = summary["adaptive_improvement_percent"]
    assert improvement["pairs"] == 6 and improvement["share_improved"] == 1.0


def test_passes_are_checks_verdicts(tmp_path, capsys):
    """The benchmark itself as a one-axis sweep: each row's figures and verdict are
    what `check` says of the same scenario's log."""
    code, out = sweep(tmp_path, "--vary", "controller.ks_n_s_per_m=55,80", "--spec", str(SPEC))
    assert code == 0
    rows = {(r["mode"], r["controller.ks_n_s_per_m"]): r for r in table(out)}
    assert main(["simulate", "--mcap", str(tmp_path / "bench.mcap")]) == 0
    capsys.readouterr()
    for mode in ("fixed", "adaptive"):
        code = main(["check", str(tmp_path / f"bench-{mode}.mcap"), "--spec", str(SPEC), "--json"])
        report = json.loads(capsys.readouterr().out)
        row = rows[(mode, "55.0")]
        assert row["passed"] == str(int(report["passed"])) and code == (
            0 if report["passed"] else 1
        )
        for criterion in report["criteria"]:
            if criterion["metric"] in row:
                assert float(row[criterion["metric"]]) == pytest.approx(
                    criterion["value"], rel=1e-9, abs=1e-12
                )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["modes"]["adaptive"]["passed"] >= 1 and summary["modes"]["fixed"]["passed"] == 0


def test_monte_carlo_is_reproducible_and_written_whole(tmp_path, capsys):
    argv = [
        *SHORT,
        "--samples",
        "40",
        "--seed",
        "7",
        "--distribution",
        "stage.mass_kg=normal(0.65,0.05)",
        "--distribution",
        "stage.coulomb_friction_n=uniform(0.3,0.8)",
    ]
    assert sweep(tmp_path, *argv, out="a")[0] == 0
    assert sweep(tmp_path, *argv, out="b")[0] == 0
    capsys.readouterr()
    assert (tmp_path / "a" / "scenarios.csv").read_bytes() == (
        tmp_path / "b" / "scenarios.csv"
    ).read_bytes()
    assert len(table(tmp_path / "a")) == 80
    import pyarrow.parquet as pq

    parquet = pq.read_table(tmp_path / "a" / "scenarios.parquet").to_pydict()
    assert parquet["rms_error_um"] == [float(r["rms_error_um"]) for r in table(tmp_path / "a")]


def test_plots_for_each_kind(tmp_path, capsys):
    for name, argv in {
        "one": ["--vary", "stage.mass_kg=0.5,0.7,0.9"],
        "two": ["--vary", "stage.mass_kg=0.5,0.9", "--vary", "controller.ks_n_s_per_m=30,80"],
        "mc": ["--samples", "6", "--distribution", "stage.mass_kg=uniform(0.5,0.9)"],
    }.items():
        code = main(["sweep", *SHORT, *argv, "--out", str(tmp_path / name), "--workers", "1"])
        assert code == 0 and (tmp_path / name / "sweep.png").stat().st_size > 10_000
    capsys.readouterr()


@pytest.mark.parametrize(
    "argv, needle",
    [
        ([], "an empty sweep"),
        (["--vary", "stage.nope=1,2"], "unknown parameter 'nope'"),
        (["--vary", "stage.mass_kg=0.5:0.9:1"], "needs at least 2"),
        (["--distribution", "stage.mass_kg=normal(0.65,0.5)"], "refused"),
        (["--vary", "stage.mass_kg=0.5,0.6", "--spec", "{spec}"], "unknown metric 'speed'"),
        (["--vary", "stage.mass_kg=0.5,0.6", "--spec", "{lines}"], "is not a line"),
        (
            ["--vary", "stage.mass_kg=0.5,0.6", "--distribution", "stage.mass_kg=uniform(1,2)"],
            "not both",
        ),
        (["--vary", "stage.mass_kg=0.5,0.6", "--scheduler", "tcp://127.0.0.1:9"], "cannot reach"),
        (["--vary", "stage.mass_kg=0.5,0.6", "--workers", "0"], "--workers"),
        (["--distribution", "stage.mass_kg=uniform(0.5,0.6)", "--until-ci", "0.05"], "--spec"),
        (
            ["--vary", "stage.mass_kg=0.5,0.6", "--spec", "{acceptance}", "--until-ci", "0.05"],
            "is for Monte Carlo",
        ),
        *(
            (
                ["--distribution", "stage.mass_kg=uniform(0.5,0.6)", "--spec", "{acceptance}"]
                + ["--until-ci", width],
                "between 0 and 1",
            )
            for width in ("0", "1", "-0.1", "1.5", "nan")
        ),
    ],
)
def test_bad_input_stops_before_any_work(tmp_path, capsys, argv, needle):
    (tmp_path / "spec.yaml").write_text("limits: {speed: 1}")
    (tmp_path / "lines.yaml").write_text("limits: {line_reference_7_um: 1}")
    argv = [
        a.format(spec=tmp_path / "spec.yaml", lines=tmp_path / "lines.yaml", acceptance=SPEC)
        for a in argv
    ]
    code = main(["sweep", *argv, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: ") and needle in err and err.count("\n") == 1
    assert not (tmp_path / "out" / "scenarios.csv").exists()


def test_outputs_are_not_overwritten_unasked(tmp_path, capsys):
    argv = [*SHORT, "--vary", "stage.mass_kg=0.5,0.6"]
    assert sweep(tmp_path, *argv)[0] == 0
    code, _ = sweep(tmp_path, *argv)
    assert code == 2 and "--overwrite" in capsys.readouterr().err
    assert sweep(tmp_path, *argv, "--overwrite")[0] == 0


def run_cli(*argv, **kwargs):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "precision_stage_ros", *argv],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


def first_progress_line(proc: subprocess.Popen) -> str:
    """The first line of the progress on stderr, after the cold start's note (the
    suite's cache may not have this sweep's kernel yet)."""
    assert proc.stderr is not None
    line = proc.stderr.readline()
    if line.startswith("sweep: compiling the batch kernel"):
        line = proc.stderr.readline()
    return line


@pytest.mark.multiprocess
@pytest.mark.parametrize(
    ("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"]
)
def test_a_stop_keeps_the_rows_finished(tmp_path, signum, code):
    out = tmp_path / "out"
    proc = run_cli(
        "sweep",
        "--vary",
        "stage.mass_kg=0.4:1.0:400",
        "--out",
        str(out),
        "--workers",
        "2",
        "--progress",
        "--no-plot",
    )
    try:
        assert proc.stderr is not None
        line = first_progress_line(proc)  # the first chunk is done: some rows exist
        assert "runs" in line, line
        proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == code, stderr
    assert "error: interrupted; the rows finished are kept" in stderr
    assert "Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    rows = table(out)
    assert summary["interrupted"] and 0 < summary["finished"] == len(rows) < 800
    assert all(r["rms_error_um"] not in ("", "nan") for r in rows)
    # The table read alone says it is not the whole sweep (issue 25).
    assert all(r["sweep_interrupted"] == "1" for r in rows)


@pytest.mark.multiprocess
def test_workers_and_a_dask_cluster_give_the_one_process_table(tmp_path, capsys):
    from distributed import LocalCluster

    argv = [
        *SHORT,
        "--samples",
        "70",
        "--seed",
        "3",
        "--distribution",
        "stage.mass_kg=uniform(0.45,0.95)",
        "--distribution",
        "controller.force_limit_n=choice(1.0,5.0)",
        # 1 N is below the bounds' force budget (3.6 N): saturating rows on purpose.
        "--allow-infeasible-reference",
    ]
    assert sweep(tmp_path, *argv, out="one")[0] == 0
    code = main(["sweep", *argv, "--out", str(tmp_path / "two"), "--no-plot", "--workers", "2"])
    assert code == 0
    # Workers as processes of their own, on loopback. The dashboard cannot be turned off
    # here (None still serves it on 8787): on loopback and a free port, so that two
    # suites at once do not meet on 8787 (seen: "Port 8787 is already in use").
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
    ) as cluster:
        code = main(
            [
                "sweep",
                *argv,
                "--out",
                str(tmp_path / "dask"),
                "--no-plot",
                "--scheduler",
                cluster.scheduler_address,
            ]
        )
    assert code == 0
    capsys.readouterr()
    one = (tmp_path / "one" / "scenarios.csv").read_bytes()
    assert (tmp_path / "two" / "scenarios.csv").read_bytes() == one
    assert (tmp_path / "dask" / "scenarios.csv").read_bytes() == one
    assert any(r["saturation_duty"] != "0.0" for r in table(tmp_path / "one"))


def test_an_unreachable_scheduler_is_one_line_to_the_end_of_the_process(tmp_path):
    # Issue 25, R6: the error line came, then a TimeoutError traceback from the half-made
    # Dask client's __del__ as the process ended. Port 9 on loopback: nobody listens.
    proc = run_cli(
        "sweep",
        "--out",
        str(tmp_path / "out"),
        "--no-plot",
        "--vary",
        "stage.mass_kg=0.5,0.6",
        "--scheduler",
        "tcp://localhost:9",
    )
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 2, stderr
    assert stderr.startswith("error: --scheduler tcp://localhost:9: cannot reach") and (
        stderr.count("\n") == 1
    ), stderr


def test_a_second_sweep_on_the_same_out_is_refused_while_the_first_runs(tmp_path, capsys):
    # Issue 25, R7: both printed "written to" and one result was gone.
    out = tmp_path / "same"
    first = run_cli(
        "sweep", "--vary", "stage.mass_kg=0.4:1.0:400", "--out", str(out), "--workers", "1",
        "--progress", "--no-plot",
    )  # fmt: skip
    try:
        assert first.stderr is not None
        assert "runs" in first_progress_line(first)  # running, and holding --out
        for extra in ([], ["--overwrite"]):
            code = main(["sweep", *SHORT, "--vary", "stage.mass_kg=0.5,0.6", "--out", str(out),
                         "--no-plot", *extra])  # fmt: skip
            err = capsys.readouterr().err
            assert code == 2 and err.count("\n") == 1, err
            assert "is in use by another running sweep" in err
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=120)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    # The first one's table is whole (written beside itself, renamed into place).
    pq = pytest.importorskip("pyarrow.parquet")
    assert pq.read_table(out / "scenarios.parquet").num_rows == len(table(out)) > 0
    assert not [p.name for p in out.iterdir() if p.name.endswith(".partial")]
    # Once it has ended, --out is free again.
    assert main(["sweep", *SHORT, "--vary", "stage.mass_kg=0.5,0.6", "--out", str(out),
                 "--no-plot", "--overwrite"]) == 0  # fmt: skip


def test_a_scenario_that_diverges_is_a_row_marked_diverged(tmp_path, capsys):
    # Issue 25, R2: an OverflowError ended the sweep with nothing written. A stiffness
    # of 1e9 N/m (a 6 kHz mode at 0.65 kg, sampled at 10 kHz) leaves the floats.
    spec = tmp_path / "spec.yaml"
    spec.write_text("limits:\n  max_force_n: 1000.0\n")
    code, out = sweep(
        tmp_path, *SHORT, "--vary", "stage.stiffness_n_per_m=250.0,1e9", "--spec", str(spec)
    )
    text = capsys.readouterr().out
    assert code == 0
    rows = table(out)
    diverged = [r for r in rows if r["diverged"] == "1"]
    assert {r["stage.stiffness_n_per_m"] for r in diverged} == {"1000000000.0"}
    assert len(diverged) == 2  # both modes
    for row in diverged:
        assert row["passed"] == "0" and row["failed"].split()[0] == "diverged"
        assert row["rms_error_um"] == row["max_force_n"] == "nan"
    assert all(r["passed"] == "1" for r in rows if r["diverged"] == "0")
    assert "2 run(s) diverged" in text
    assert json.loads((out / "summary.json").read_text())["diverged"] == 2


def test_overwrite_leaves_no_output_of_the_sweep_before(tmp_path, capsys):
    """A plot from an earlier sweep is not kept (and listed as written) beside a new
    table made with --no-plot."""
    argv = ["sweep", *SHORT, "--vary", "stage.mass_kg=0.5,0.6", "--workers", "1"]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 0
    had_plot = (tmp_path / "out" / "sweep.png").exists()
    capsys.readouterr()
    assert main([*argv, "--out", str(tmp_path / "out"), "--overwrite", "--no-plot"]) == 0
    out = capsys.readouterr().out
    assert not (tmp_path / "out" / "sweep.png").exists()
    assert "sweep.png" not in out.splitlines()[-1], (had_plot, out)


def test_the_share_failing_each_criterion_is_the_tables_with_wilsons_interval(tmp_path):
    """summary.json's per-criterion counts are the table's own (each row's failed
    criteria, counted here), and each interval is Wilson's (scipy's, written apart)."""
    from scipy.stats import binomtest

    code, out = sweep(
        tmp_path, *SHORT, "--vary", "controller.ks_n_s_per_m=5,55,400", "--spec", str(SPEC)
    )
    assert code == 0
    rows = table(out)
    summary = json.loads((out / "summary.json").read_text())
    for mode, entry in summary["modes"].items():
        mine = [r for r in rows if r["mode"] == mode]
        failed = [r["failed"].split() for r in mine]
        assert entry["failing"]["count"] == sum(bool(f) for f in failed)
        for name, share in entry["criteria"].items():
            count = sum(name in f or "diverged" in f for f in failed)
            assert (share["count"], share["runs"]) == (count, len(mine)), name
            ci = binomtest(count, len(mine)).proportion_ci(method="wilson")
            assert share["ci95"] == pytest.approx([ci.low, ci.high], abs=1e-12)


def test_until_ci_stops_once_every_interval_is_that_narrow(tmp_path, capsys):
    """It stops after the first round whose every interval (Wilson's, from the table's
    own verdicts, by scipy) is narrower than W: not before (the intervals of the rounds
    before, from the table's first rows, were not), and its rows are a plain sweep's of
    as many draws (the same seed, the same first draws)."""
    from scipy.stats import binomtest

    def widths(rows):
        out = {}
        for mode in ("fixed", "adaptive"):
            mine = [r for r in rows if r["mode"] == mode]
            failing = sum(r["passed"] == "0" for r in mine)
            ci = binomtest(failing, len(mine)).proportion_ci(method="wilson")
            out[mode] = ci.high - ci.low
        return out

    # ks from 5 to 400: some fixed runs fail the spec and some pass.
    vary = ["--distribution", "controller.ks_n_s_per_m=uniform(5,400)", "--seed", "3"]
    code, out = sweep(
        tmp_path, *SHORT, *vary, "--samples", "3000", "--spec", str(SPEC), "--until-ci", "0.12"
    )
    said = capsys.readouterr().out
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    until = summary["until_ci"]
    rows = table(out)
    done = until["scenarios"]
    assert until["reached"] and until["max_scenarios"] == 3000 and done < 3000
    assert len(rows) == 2 * done == summary["finished"] == summary["scenarios"]
    assert "every interval narrower after" in said
    assert until["widths"] == pytest.approx(widths(rows), abs=1e-12)
    assert all(w < 0.12 for w in until["widths"].values())
    # The rounds: 128 draws, then 256, 512, 1024 more... It stopped at a round's end,
    # and at the round's end before, some interval was still 0.12 or wider.
    ends = [128, 384, 896, 1920]
    assert done in ends
    for before in ends[: ends.index(done)]:
        assert max(widths([r for r in rows if int(r["pair"]) < before]).values()) >= 0.12
    assert done > 128  # this spread needs more than one round: the test covers a second
    code, plain = sweep(tmp_path, *SHORT, *vary, "--samples", str(done), out="plain")
    capsys.readouterr()
    metrics = ("rms_error_um", "peak_error_um", "max_force_n")
    assert [[r[m] for m in metrics] for r in table(plain)] == [
        [r[m] for m in metrics] for r in rows
    ]


def test_until_ci_that_is_not_a_number_is_argparses_usage_error(tmp_path, capsys):
    argv = ["--distribution", "stage.mass_kg=uniform(0.5,0.6)", "--until-ci", "wide"]
    with pytest.raises(SystemExit) as exited:
        main(["sweep", *argv, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert exited.value.code == 2 and "argument --until-ci: invalid float value: 'wide'" in err


def test_until_ci_not_reached_says_how_wide_it_stayed(tmp_path, capsys):
    vary = ["--distribution", "controller.ks_n_s_per_m=uniform(5,400)"]
    code, out = sweep(
        tmp_path, *SHORT, *vary, "--samples", "20", "--spec", str(SPEC), "--until-ci", "0.001"
    )
    said = capsys.readouterr().out
    assert code == 0
    until = json.loads((out / "summary.json").read_text())["until_ci"]
    assert not until["reached"] and until["scenarios"] == 20
    assert all(w >= 0.001 for w in until["widths"].values())
    assert "WARNING: --until-ci 0.001 not reached" in said and len(table(out)) == 40


def test_a_chunk_of_long_runs_holds_what_its_memory_bound_allows():
    """A chunk keeps its runs' signals whole (analysis/sweep.CHUNK_BYTES): 32 runs of the
    2 s benchmark, but a sweep that reaches 10-minute runs (6,000,000 samples, 294 MB of
    signals each) takes one point a chunk; the bound follows the longest run, which a
    --vary of the duration sets."""
    from precision_stage_ros.analysis.sweep import BYTES_PER_SAMPLE, CHUNK_BYTES
    from precision_stage_ros.app.cli import build_parser
    from precision_stage_ros.app.sweep import build_plan, per_chunk

    def plan(*argv):
        return build_plan(build_parser().parse_args(["sweep", *argv]))

    short = plan("--vary", "stage.mass_kg=0.5,0.6")
    assert short.longest_samples == 20_000 and per_chunk(short) == 16  # 32 runs, both modes
    long = plan("--vary", "stage.duration_s=2,600")
    assert long.longest_samples == 6_000_000 and per_chunk(long) == 1
    minute = plan("--vary", "stage.duration_s=2,60", "--mode", "adaptive")
    runs, run_bytes = per_chunk(minute), BYTES_PER_SAMPLE * 600_000
    assert runs * run_bytes <= CHUNK_BYTES < (runs + 1) * run_bytes

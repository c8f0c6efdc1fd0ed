"""Issue 11, points 1-3, end to end through the analysis: runs that do not hear
each other, peers whose loss is noticed, and figures over all that happened.

Each test makes the failure happen to real node processes and then checks what
``analyze`` (or ``benchmark``) says of the run: a fault test is done when the
report tells the truth, not when the nodes behave."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from precision_stage_ros.analysis.report import analyze
from precision_stage_ros.analysis.report_text import format_analysis
from precision_stage_ros.app.cli import main
from precision_stage_ros.io.mcap_log import read_log

from .conftest import children_of

pytestmark = pytest.mark.ros  # starts ROS 2 node processes

QUICK = {"peer_timeout_s": 1.0, "finish_timeout_s": 3.0}


def _cli(*argv: str, **popen) -> subprocess.Popen:
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    return subprocess.Popen(
        [sys.executable, "-m", "precision_stage_ros.app.cli", *argv],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **popen,
    )


# ---------------------------------------------------------------- 1. isolated runs


def test_two_benchmarks_at_once_both_give_the_simulate_figures(tmp_path, capsys):
    params = tmp_path / "short.yaml"
    params.write_text("stage:\n  ros__parameters: {duration_s: 0.3}\n")
    assert (
        main(
            [
                "simulate",
                "--params-file",
                str(params),
                "--mode",
                "fixed",
                "--settling-time",
                "0.1",
                "--json",
            ]
        )
        == 0
    )
    expected = json.loads(capsys.readouterr().out)["fixed"]
    runs = [
        _cli(
            "benchmark",
            "--params-file",
            str(params),
            "--mode",
            "fixed",
            "--json",
            "--settling-time",
            "0.1",
            "--output-dir",
            str(tmp_path / name),
        )
        for name in ("a", "b")
    ]
    results = [run.communicate(timeout=300) for run in runs]
    for run, (out, err) in zip(runs, results):
        assert run.returncode == 0, err
        got = json.loads(out)["fixed"]
        assert got["samples"] == 3000 and got["missed_samples"] == 0
        for key in ("rms_error_um", "peak_error_um", "max_force_n", "saturated_samples"):
            assert got[key] == expected[key], key


def test_a_second_stage_on_the_loop_never_passes_for_one_run(tmp_path, nodes):
    """Refused at start by name when the graph shows the first stage in time; else
    the controller sees its samples come again and leaves, naming both, and the
    run ends. Either way every node leaves, and analyze says the log is not one
    whole run."""
    log = tmp_path / "two.mcap"
    # The default peer timeouts (5 s): with 1 s, a logger starved for 1.6 s on a busy
    # machine (fresh-clone CI beside other work, 2026-12-22) then saw no sample for 1 s
    # and left with exit 1 before the test's SIGINT, in the path where the second stage
    # is refused and the run goes on. The other path ends by the peer timeouts too, 5 s
    # later each.
    nodes.start("logger", "logger", {"output_path": str(log)})
    controller = nodes.start("controller", "controller", stderr=subprocess.PIPE)
    first = nodes.start(
        "stage",
        "stage",
        {"duration_s": 10.0},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    nodes.progress()
    second = nodes.start(
        "second",
        "stage",
        {"duration_s": 10.0},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    code = second.wait(timeout=90)
    err = second.stderr.read().decode()
    if code == 2:  # refused at start
        assert "another stage shares this topic" in err and "/stage" in err, err
        others = (first, controller, nodes.procs["logger"])
        for proc in others:
            proc.send_signal(signal.SIGINT)
        for proc in others:
            assert proc.wait(timeout=30) == 0
        return
    # It ran: the controller named the two stages and left; both stages ended.
    controller_code = controller.wait(timeout=60)
    controller_err = controller.stderr.read().decode()
    first_code = first.wait(timeout=60)
    said = (
        f"second stage: exit {code}, stderr {err!r}\ncontroller: exit {controller_code}, "
        f"stderr {controller_err!r}\nfirst stage: exit {first_code}, "
        f"stderr {first.stderr.read().decode()!r}"
    )
    assert controller_code == 1, said
    assert "another stage shares this topic" in controller_err, said
    assert code == 1 and first_code == 1, said
    nodes.procs["logger"].wait(timeout=60)
    result = analyze(log)
    assert result.cut_short, format_analysis(result)


def test_a_killed_controller_ends_the_run_and_analyze_counts_it(tmp_path, nodes):
    log = tmp_path / "no-controller.mcap"
    logger = nodes.start("logger", "logger", {"output_path": str(log)})
    nodes.start("controller", "controller")
    stage = nodes.start(
        "stage",
        "stage",
        {"duration_s": 5.0, "command_timeout_s": 0.05, "peer_timeout_s": 1.0},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    nodes.progress()
    nodes.kill("controller")
    assert stage.wait(timeout=60) == 1
    assert "the controller stopped answering mid-run" in stage.stderr.read().decode()
    assert logger.wait(timeout=60) == 0  # it recorded all the stage sent

    result = analyze(log)
    text = format_analysis(result)
    # The stage ended the run early, and its last samples went unanswered at 0 N.
    assert any("of the scenario's 50000 samples" in r for r in result.cut_short), text
    assert result.missed_samples >= 1 and result.unanswered_samples >= 1
    assert result.stage_samples == result.true_error_samples + int(
        np.count_nonzero(result.stage_time_s < result.settling_time_s)
    )
    assert "not answered by the controller" in text


def test_a_second_controller_ends_the_run_by_name(tmp_path, nodes):
    log = tmp_path / "two-controllers.mcap"
    nodes.start("logger", "logger", {"output_path": str(log)})
    nodes.start("controller", "controller")
    stage = nodes.start(
        "stage", "stage", {"duration_s": 10.0}, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    nodes.progress()
    nodes.start("second", "controller")
    assert stage.wait(timeout=90) == 1
    err = stage.stderr.read().decode()
    assert "answered twice" in err and "another controller shares this topic" in err, err
    for name in ("controller", "second", "logger"):
        assert nodes.procs[name].wait(timeout=60) in (0, 1), name
    result = analyze(log)
    assert result.cut_short, format_analysis(result)


def test_stage_and_controller_must_agree_on_the_sample_rate(tmp_path, nodes):
    log = tmp_path / "rates.mcap"
    nodes.start("logger", "logger", {"output_path": str(log)})
    # Whichever gives up waiting for a peer does so well within the test's wait.
    patience = {"subscriber_timeout_s": 15.0}
    controller = nodes.start(
        "controller", "controller", {"sample_rate_hz": 5000.0, **patience}, stderr=subprocess.PIPE
    )
    stage = nodes.start("stage", "stage", patience, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    needle = "sample_rate_hz: the controller has 5000.0, the stage 10000.0"
    codes, errors = {}, {}
    for name, proc in (("stage", stage), ("controller", controller)):
        codes[name] = proc.wait(timeout=60)
        errors[name] = proc.stderr.read().decode()
    # Each refuses once it sees the other; the one that sees it first leaves, and
    # the other may then see nobody to disagree with (and gives up waiting for a
    # peer). Either way the run never starts, and at least one says why.
    refused = [name for name in codes if codes[name] == 2]
    assert refused and all(needle in errors[name] for name in refused), (codes, errors)
    assert set(codes.values()) <= {1, 2}, (codes, errors)
    assert stage.stdout.read() == b""  # not a sample was run
    nodes.procs["logger"].send_signal(signal.SIGINT)
    assert nodes.procs["logger"].wait(timeout=30) == 0


def test_a_stage_that_leaves_before_the_run_is_not_waited_for_forever(tmp_path, nodes, capsys):
    # The sample-rate test above, made certain: the controller has found its
    # readers and waits for the first sample when the stage leaves without starting
    # (here it waits for a third encoder reader that never comes, and gives up).
    log = tmp_path / "never-started.mcap"
    nodes.start("logger", "logger", {"output_path": str(log)})
    controller = nodes.start("controller", "controller", QUICK, stderr=subprocess.PIPE)
    # 15 s for the stage to see the two readers there are: beside busy_suite and a
    # second suite on the 2 cores (fresh-clone CI, 2026-12-21) it saw none in 5 s.
    stage = nodes.start(
        "stage",
        "stage",
        {"encoder_subscribers": 3, "subscriber_timeout_s": 15.0},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert stage.wait(timeout=90) == 1
    assert "stage/encoder has 2 of 3" in stage.stderr.read().decode()
    assert stage.stdout.read() == b""  # not a sample was run
    assert controller.wait(timeout=30) == 1
    err = controller.stderr.read().decode()
    assert "the stage left before the run began" in err, err
    nodes.procs["logger"].send_signal(signal.SIGINT)
    assert nodes.procs["logger"].wait(timeout=30) == 0
    # What the log says of it: a run that never began, not a result.
    assert main(["analyze", str(log)]) == 2
    assert "has no /stage/encoder messages" in capsys.readouterr().err


# ------------------------------------------------------- 2. a lost peer is noticed


def test_a_killed_stage_ends_the_run_and_analyze_says_it_was_cut_short(tmp_path, nodes, capsys):
    log = tmp_path / "lost.mcap"
    logger = nodes.start(
        "logger", "logger", {"output_path": str(log), "peer_timeout_s": 1.0}, stderr=subprocess.PIPE
    )
    controller = nodes.start("controller", "controller", QUICK, stderr=subprocess.PIPE)
    nodes.start("stage", "stage", {"duration_s": 5.0}, stdout=subprocess.PIPE)
    nodes.progress()
    nodes.kill("stage")
    # Both leave on their own, within the peer timeout (plus start-up slack).
    assert controller.wait(timeout=30) == 1
    assert "the stage stopped mid-run" in controller.stderr.read().decode()
    assert logger.wait(timeout=30) == 1
    assert "the log is marked as cut short" in logger.stderr.read().decode()

    run = read_log(log)
    assert run.complete  # the logger finished the file
    assert run.run_record is not None and run.run_record.outcome == "stage_lost"
    result = analyze(log)
    assert result.cut_short
    text = format_analysis(result)
    assert "cut short" in text and "of the scenario's 50000 samples" in text
    assert main(["replay", str(log)]) == 0
    assert "the run was cut short" in capsys.readouterr().out


def test_benchmark_reports_a_failing_stage_at_once(tmp_path):
    params = tmp_path / "bad.yaml"
    # The CLI's own check passes (no harmonics); rcl cannot type an empty list, so
    # the stage node exits 2 at start: benchmark must say so at once, in its words.
    params.write_text(
        "stage:\n  ros__parameters: {duration_s: 0.3, ripple_sin_n: [], ripple_cos_n: []}\n"
    )
    run = _cli(
        "benchmark",
        "--params-file",
        str(params),
        "--mode",
        "fixed",
        "--output-dir",
        str(tmp_path / "out"),
    )
    out, err = run.communicate(timeout=120)
    assert run.returncode == 2, err
    assert "stage exited with code 2" in err and "ripple_sin_n" in err, err
    # At once: the stage's own error, not the run timeout's (600 s; the wait above
    # would have failed long before it).
    assert "did not finish" not in err and "timed out" not in err, err


def test_sigterm_to_benchmark_stops_every_node(tmp_path):
    params = tmp_path / "long.yaml"
    params.write_text("stage:\n  ros__parameters: {duration_s: 20.0}\n")
    run = _cli(
        "benchmark",
        "--params-file",
        str(params),
        "--mode",
        "fixed",
        "--output-dir",
        str(tmp_path / "out"),
    )
    deadline = time.monotonic() + 120
    while len(children := children_of(run.pid)) < 3 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert len(children) == 3
    time.sleep(2.0)
    run.send_signal(signal.SIGTERM)
    _, err = run.communicate(timeout=60)
    assert run.returncode == 128 + signal.SIGTERM, err
    assert "stopped by SIGTERM" in err
    assert "killed" not in err, err  # each node left on SIGINT, cleanly
    for pid in children:  # stopped by the benchmark, not orphaned
        assert (
            not Path(f"/proc/{pid}").exists()
            or Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"
        ), pid


# ------------------------------------------- 3. figures over what happened, all of it


def test_a_stalled_controller_is_counted_and_the_true_error_covers_every_sample(
    tmp_path, nodes, capsys
):
    log = tmp_path / "stalled.mcap"
    nodes.start("logger", "logger", {"output_path": str(log)})
    controller = nodes.start("controller", "controller", stderr=subprocess.PIPE)
    # After a 3 s SIGSTOP the answers came back up to ~5 s later here (the DDS
    # transport recovering what was queued), so the stage's default 5 s peer
    # timeout could end the run; this test is of a stall that the run survives.
    stage = nodes.start(
        "stage",
        "stage",
        {"duration_s": 2.0, "command_timeout_s": 0.2, "peer_timeout_s": 30.0},
        stdout=subprocess.PIPE,
    )
    nodes.progress()
    nodes.progress()
    controller.send_signal(signal.SIGSTOP)
    time.sleep(3.0)
    controller.send_signal(signal.SIGCONT)
    summary = [json.loads(line) for line in stage.stdout][-1]["summary"]
    for name, proc in nodes.procs.items():
        assert proc.wait(timeout=60) == 0, name
    assert summary["missed_samples"] > 0
    # The watchdog names the one that was late: the controller itself.
    assert "the controller itself did not run" in controller.stderr.read().decode()

    result = analyze(log)
    assert not result.cut_short  # every sample of the stage is in the log
    # Two figures, each under its own name (issue 25: both were "missed", 4 against 0):
    # the stage's count of commands that came after its deadline, and analyze's of the
    # samples whose applied force is not the controller's command. Every such sample had
    # a late command; a late command equal to what was applied instead (here: the
    # latched controller's safe 0 N) left its sample steered as the controller said.
    assert result.missed_samples <= summary["missed_samples"]
    settled = int(np.count_nonzero(result.stage_time_s >= result.settling_time_s))
    assert result.stage_samples == 20_000 and result.true_error_samples == settled
    # After the latch the stage is held at 0 N: the true error is the measure of
    # the run, and it is large; the measured figures say what they leave out.
    assert result.faulted_samples > 0
    assert result.true_rms_error_um > 100.0
    assert (
        result.measured_error_samples + result.rejected_samples + result.unanswered_samples
        == settled
    )
    text = format_analysis(result)
    assert "rejected by the supervisor" in text
    assert "samples the controller did not steer" in text
    as_json = result.as_dict()
    assert as_json["faulted_samples"] == result.faulted_samples
    assert as_json["true_error_samples"] == settled

    # Every command tells the same truth of it (R1 of issue 25: check passed it, and
    # replay's "logged" said 8 um, from the measured error alone).
    spec = tmp_path / "spec.yaml"
    spec.write_text("limits:\n  rms_error_um: 10.0\n")
    assert main(["check", str(log), "--spec", str(spec), "--json"]) == 1
    (verdict,) = [
        c for c in json.loads(capsys.readouterr().out)["criteria"] if c["metric"] == "rms_error_um"
    ]
    assert verdict["value"] == pytest.approx(result.true_rms_error_um, rel=1e-9)
    assert not verdict["passed"]
    assert main(["replay", str(log), "--set", "controller.ks_n_s_per_m=56.0", "--json"]) == 0
    logged = json.loads(capsys.readouterr().out)["logged"]
    assert logged["true_rms_error_um"] == pytest.approx(result.true_rms_error_um, rel=1e-9)
    assert logged["impaired"] is True and logged["faulted_samples"] == result.faulted_samples
    # benchmark reads its figures the same way (app.pipeline.read_result).
    from precision_stage_ros.analysis.figures import figures_of
    from precision_stage_ros.app.pipeline import read_result

    _run, figures = read_result(log, expected_samples=20_000)
    assert figures == figures_of(result)
    # And the truth itself, from stage/state and the reference's closed form.
    assert closed_form_true_rms_um(log) == pytest.approx(result.true_rms_error_um, rel=1e-9)


def closed_form_true_rms_um(log: Path) -> float:
    """x_k − q_d(t_k) over the settled samples of the benchmark's scenario, from the
    logged stage/state and the reference's sines written out here."""
    state = read_log(log).joint_states("/stage/state")
    t_s = np.rint(state.stamp_ns / 1e5) / 1e4
    q_d = 4e-4 * np.sin(2 * np.pi * 2.0 * t_s) + 1.5e-4 * np.sin(2 * np.pi * 5.0 * t_s)
    e = (state.position[:, 0] - q_d)[t_s >= 0.2]
    return 1e6 * float(np.sqrt(np.mean(e**2)))


def test_a_stalled_stage_latches_the_watchdog_and_every_command_gives_its_true_error(
    tmp_path, nodes, capsys
):
    """The stage stopped for 2 s (SIGSTOP): to the controller the encoder went silent
    for longer than encoder_timeout_s, so its watchdog latches and the stage is held at
    the safe force for the rest of the run. benchmark's reading, check and replay each
    give analyze's figure for it, which is the closed form's, and judge it by that."""
    from precision_stage_ros.analysis.figures import figures_of
    from precision_stage_ros.app.pipeline import read_result

    log = tmp_path / "stage_stalled.mcap"
    nodes.start("logger", "logger", {"output_path": str(log)})
    controller = nodes.start("controller", "controller", stderr=subprocess.PIPE)
    stage = nodes.start("stage", "stage", {"duration_s": 2.0}, stdout=subprocess.PIPE)
    nodes.progress()
    nodes.progress()
    stage.send_signal(signal.SIGSTOP)
    time.sleep(2.0)
    stage.send_signal(signal.SIGCONT)
    # A no-hang guard, not a speed check: the 2 s run took 83 s beside busy_suite and a
    # second suite on the 2 cores (fresh-clone CI, 2026-12-21), past a 60 s wait.
    for name, proc in nodes.procs.items():
        assert proc.wait(timeout=240) == 0, name
    assert "no encoder sample for" in controller.stderr.read().decode()
    result = analyze(log)
    assert result.complete and not result.cut_short
    assert result.stage_samples == 20_000 and result.faulted_samples > 0
    truth_um = closed_form_true_rms_um(log)
    assert result.true_rms_error_um == pytest.approx(truth_um, rel=1e-9)
    assert truth_um > 100.0  # held at 0 N against a 0.55 mm reference
    _run, figures = read_result(log, expected_samples=20_000)
    assert figures == figures_of(result) and figures.impaired
    spec = tmp_path / "spec.yaml"
    spec.write_text("limits:\n  rms_error_um: 10.0\n")
    assert main(["check", str(log), "--spec", str(spec), "--json"]) == 1
    (verdict,) = [
        c for c in json.loads(capsys.readouterr().out)["criteria"] if c["metric"] == "rms_error_um"
    ]
    assert verdict["value"] == pytest.approx(truth_um, rel=1e-9) and not verdict["passed"]
    assert main(["replay", str(log), "--set", "controller.ks_n_s_per_m=56.0", "--json"]) == 0
    logged = json.loads(capsys.readouterr().out)["logged"]
    assert logged["true_rms_error_um"] == pytest.approx(truth_um, rel=1e-9)
    assert logged["impaired"] is True and logged["faulted_samples"] == result.faulted_samples


def test_a_starved_logger_does_not_call_a_live_stage_lost(tmp_path, nodes):
    """All three nodes on one core, the logger niced below the loop: it falls far
    behind, and spends long stretches on one topic's backlog. That is not the
    stage's silence (it once was: "the stage stopped mid-run" with the stage alive)."""
    one_core = {"preexec_fn": lambda: os.sched_setaffinity(0, {0})}
    log = tmp_path / "starved.mcap"
    # The default peer_timeout_s (5 s); the benchmark, run like this, once failed at
    # sample 10 000 of 20 000.
    nodes.start("logger", "logger", {"output_path": str(log)}, **one_core)
    nodes.start("controller", "controller", **one_core)
    stage = nodes.start("stage", "stage", {"duration_s": 2.0}, stdout=subprocess.PIPE, **one_core)
    for name, proc in nodes.procs.items():
        assert proc.wait(timeout=300) == 0, name
    assert json.loads(stage.stdout.read().splitlines()[-1])["summary"]["samples"] == 20_000
    run = read_log(log)
    assert run.run_record is not None and run.run_record.complete
    for topic in ("/stage/encoder", "/controller/command", "/controller/status"):
        assert run.counts[topic] == 20_000, topic

"""Signals and failures mid-run: clean exits, finished or readable logs, no DDS leftovers."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")

from precision_stage_ros.io.mcap_log import read_log
from precision_stage_ros.io.topics import PER_SAMPLE_TOPICS

from ..analysis_helpers import analyze_both_ways, replay_both_ways

pytestmark = pytest.mark.ros  # starts ROS 2 node processes


# Fast DDS's defaults (3 s heartbeat): the stop that once lost messages there.
@pytest.mark.fastdds_defaults
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_mid_run_shuts_down_cleanly(tmp_path, nodes, sig):
    from mcap.reader import make_reader

    log = tmp_path / "run.mcap"
    nodes.start("logger", "logger", {"output_path": str(log)}, stderr=subprocess.PIPE)
    nodes.start("controller", "controller", stderr=subprocess.PIPE)
    nodes.start(
        "stage", "stage", {"duration_s": 5.0}, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    assert nodes.progress()["progress"] > 0  # the run is under way
    for proc in nodes.procs.values():
        proc.send_signal(sig)
    codes = {name: proc.wait(timeout=30) for name, proc in nodes.procs.items()}
    assert codes == {"logger": 0, "controller": 0, "stage": 0}, {
        name: proc.stderr.read().decode()[-500:] for name, proc in nodes.procs.items()
    }
    with log.open("rb") as handle:
        summary = make_reader(handle).get_summary()  # present only in a finished file
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count > 0
    # And analyze tells the truth of it: a finished file of a run that was stopped,
    # every sample the stage ran counted, the gap to the scenario's 50 000 named.
    from precision_stage_ros.analysis.report import analyze
    from precision_stage_ros.analysis.report_text import format_analysis

    result = analyze(log)
    text = format_analysis(result)
    run = read_log(log)
    assert result.complete, text  # the file itself is whole
    assert result.expected_samples == 50_000
    # stage_samples: the samples whose state (and applied force) the stage published;
    # the one it had measured when the signal came was never applied.
    assert result.stage_samples == run.counts["/stage/state"] < 50_000, text
    assert run.counts["/stage/encoder"] - run.counts["/stage/state"] in (0, 1), text
    assert any("interrupted" in reason for reason in result.cut_short), text
    assert any(
        f"/stage/encoder holds {run.counts['/stage/encoder']} of the scenario's 50000 samples"
        in reason
        for reason in result.cut_short
    ), text


def test_sigkilled_logger_leaves_a_log_readable_to_its_last_chunk(tmp_path, nodes, capsys):
    from precision_stage_ros.app.cli import main

    log = tmp_path / "killed.mcap"
    nodes.start("logger", "logger", {"output_path": str(log), "chunk_size_bytes": 32768})
    nodes.start("controller", "controller")
    nodes.start("stage", "stage", {"duration_s": 5.0}, stdout=subprocess.PIPE)
    nodes.progress()
    nodes.kill("logger")
    for name in ("stage", "controller"):
        nodes.procs[name].send_signal(signal.SIGINT)
        assert nodes.procs[name].wait(timeout=30) == 0

    run = read_log(log)
    assert not run.complete
    assert run.counts["/stage/encoder"] > 0
    assert main(["analyze", str(log)]) == 0
    out = capsys.readouterr().out
    assert "read by scanning, up to the last whole chunk" in out
    assert "measured error: RMS" in out


def test_killing_and_restarting_the_controller_keeps_the_stage_safe(tmp_path, nodes):
    log = tmp_path / "restart.mcap"
    quick = {"finish_timeout_s": 3.0}
    # The logger waits this long after the last message (the controller's topics are
    # short here, so it always does): longer than Fast DDS's 3 s heartbeat, so that a
    # sample dropped on a busy machine is resent before it gives up (seen with 1 s
    # under two CPU hogs: 11 stage samples short).
    nodes.start("logger", "logger", {"output_path": str(log), "drain_timeout_s": 4.0})
    # This test is about the restart, not the watchdog: a busy machine stalled the
    # stage for over 1 s (the default encoder_timeout_s) after the restart, seen on
    # fresh-clone CI, and the latched fault's safe force left 1380 samples without a
    # reference. The watchdog has its own test below.
    patient = {**quick, "encoder_timeout_s": 60.0}
    nodes.start("controller", "controller", patient)
    stage = nodes.start(
        "stage",
        "stage",
        # The stage must wait out the restart, however long a busy machine makes it
        # (seen over 5 s, the default peer_timeout_s, under two CPU hogs).
        {"duration_s": 2.0, "command_timeout_s": 0.02, "peer_timeout_s": 120.0, **quick},
        stdout=subprocess.PIPE,
    )
    nodes.progress()
    nodes.kill("controller")
    restarted = nodes.start("restarted", "controller", patient, stderr=subprocess.PIPE)
    lines = [json.loads(line) for line in stage.stdout]
    assert stage.wait(timeout=60) == 0
    code = restarted.wait(timeout=60)
    said = restarted.stderr.read().decode(errors="replace")
    # Its run is over and answered: 0. Fast DDS can deadlock deleting a participant
    # while a peer leaves (here the SIGKILLed controller, in the graph until its lease
    # ends; seen once on fresh-clone CI, in destroy_node); lifecycle.shutdown's
    # watchdogs then end the node with that same code, the GIL held or not.
    assert code == 0, (code, said[-3000:])
    assert nodes.procs["logger"].wait(timeout=60) == 0

    summary = lines[-1]["summary"]
    assert summary["samples"] == 20_000
    assert 0 < summary["missed_samples"] < 20_000
    run = read_log(log)
    # The log is complete: every sample of the stage, and every answer that was given.
    for topic in ("/clock", "/stage/encoder", "/stage/state"):
        assert run.counts[topic] == 20_000, topic
    answered = run.counts["/controller/command"]
    assert answered <= 20_000
    applied = run.joint_states("/stage/state").effort[:, 0]
    assert np.isfinite(applied).all()
    assert np.abs(applied).max() <= 25.0
    # While the controller was gone the stage applied 0 N; the restarted one
    # ramped its force in (resume_ramp_s) instead of stepping to it.
    assert (applied == 0.0).sum() >= summary["missed_samples"]
    status = run.joint_states("/controller/status")
    restart = int(np.flatnonzero(np.diff(status.column("sample_index")) > 1)[0]) + 1
    after = status.column("force_n")[restart : restart + 300]
    assert abs(after[0]) <= 0.5
    assert np.abs(np.diff(np.concatenate([[0.0], after]))).max() <= 1.0

    # analyze pairs each answered sample with the stage's state of the same
    # stamp: true and measured error then differ only by the encoder's
    # quantisation and noise (10 nm counts, 6 nm noise), gap or no gap.
    from precision_stage_ros.analysis.report import analyze

    result = analyze(log)
    # Every answer the stage applied is in the log, or analyze says which are not:
    # a controller SIGKILLed while a busy logger is behind takes its answers in
    # flight with it (seen under two CPU hogs: 515 of them).
    assert answered + result.unlogged_answers >= 20_000 - summary["missed_samples"] - 2
    assert bool(result.unlogged_answers) == any(
        "missing from the log" in reason for reason in result.cut_short
    )
    assert np.isfinite(result.true_error_m).all()
    assert np.nanmax(np.abs(result.true_error_m - result.error_m)) < 2e-8
    assert sorted(result.interventions.started_at) == [
        0,
        restart_k := int(status.column("sample_index")[restart]),
    ]

    # Replay starts a fresh law where the restarted controller answered first,
    # with that process's own start parameters: both processes replay exactly.
    from precision_stage_ros.analysis.replay import replay_controller

    replay = replay_controller(run)
    assert replay.controller_starts == 2 and restart_k > 0
    assert replay.samples == answered
    assert replay.max_command_difference_n == 0.0
    assert replay.max_estimate_difference == 0.0

    # Read a window at a time, as a long log is, the restarted run tells the same
    # story: the same gap, the same starts, every answer replayed exactly.
    _, windowed = analyze_both_ways(log, window_messages=20_000)
    assert windowed["missed_samples"] == result.missed_samples > 0
    assert replay_both_ways(log, window_messages=20_000) == replay

    # log_time never goes back within a channel, although the restarted process
    # stamped its start snapshot with its clock before any sample (0).
    from mcap.reader import make_reader

    last: dict[int, int] = {}
    with open(log, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            assert message.log_time >= last.get(channel.id, 0), channel.topic
            last[channel.id] = message.log_time


def test_the_stage_holds_for_a_stalled_logger(tmp_path, nodes):
    """Back-pressure: a logger that stops taking (SIGSTOP here; a stalled disk in life)
    holds the stage once it is max_logger_lag_samples behind; the controller knows it
    is a hold, not an encoder stall, so the run goes on exactly as the core's."""
    import time

    from precision_stage_ros.evaluate.simulation import simulate
    from precision_stage_ros.params.config import load_scenario

    log = tmp_path / "held.mcap"
    nodes.start("logger", "logger", {"output_path": str(log)}, stderr=subprocess.PIPE)
    controller = nodes.start(
        "controller", "controller", {"encoder_timeout_s": 0.3}, stderr=subprocess.PIPE
    )
    stage = nodes.start(
        "stage", "stage", {"duration_s": 1.0, "max_logger_lag_samples": 500}, stdout=subprocess.PIPE
    )
    nodes.progress()
    logger = nodes.procs["logger"]
    logger.send_signal(signal.SIGSTOP)
    time.sleep(1.5)
    logger.send_signal(signal.SIGCONT)
    lines = [json.loads(line) for line in stage.stdout]
    for name, proc in nodes.procs.items():
        code = proc.wait(timeout=60)
        assert code == 0, (name, proc.stderr.read().decode()[-2000:] if proc.stderr else "")
    errors = controller.stderr.read().decode()

    summary = lines[-1]["summary"]
    # It held (how long depends on how far behind the logger it got before the stop's
    # end: 0.34 s of the 1.5 s on a busy machine, fresh-clone CI 2026-12-22; no timing
    # is asserted).
    assert summary["logger_holds"] >= 1 and summary["logger_hold_s"] > 0.0
    # The hold is never taken for an encoder stall (unless the controller was held up
    # itself, below, when it says so and cannot tell whose the silence was).
    own_stall = "the controller itself did not run" in errors
    assert own_stall or "no encoder sample" not in errors, errors
    run = read_log(log)
    for topic in PER_SAMPLE_TOPICS:
        assert run.counts[topic] == 10_000, topic
    status = run.joint_states("/controller/status")
    if own_stall:
        # The controller was held up itself (seen once, on a fresh-clone CI run: 1 s,
        # the length of Fast DDS's shared-memory health check when a stopped reader's
        # port is full). It said so, latched, and the run counts what that cost.
        assert status.column("watchdog_expired").max() == 1
        assert summary["missed_samples"] > 0 or status.column("fault_count").max() > 0
        return
    assert summary["missed_samples"] == 0
    assert status.column("fault_count").max() == 0
    assert status.column("watchdog_expired").max() == 0
    scenario = load_scenario(overrides={"stage": {"duration_s": 1.0}})
    core = simulate(scenario.stage, scenario.controller)
    np.testing.assert_allclose(
        run.joint_states("/controller/command").effort[:, 0], core.force_n, rtol=0, atol=1e-12
    )


@pytest.mark.parametrize("delay_s", [0.05, 0.3, 0.6, 1.0])
def test_a_signal_during_start_up_is_a_clean_stop(tmp_path, nodes, delay_s):
    """SIGINT while a node is still being made (its services, its publishers) ends it
    with exit 0 and no traceback (seen: a busy machine's slow start raised
    'rcl node's context is invalid' from the parameter service)."""
    logger = nodes.start(
        "logger", "logger", {"output_path": str(tmp_path / "early.mcap")}, stderr=subprocess.PIPE
    )
    controller = nodes.start("controller", "controller", stderr=subprocess.PIPE)
    time.sleep(delay_s)
    for proc in (logger, controller):
        proc.send_signal(signal.SIGINT)
    for proc in (logger, controller):
        lost = False
        try:
            code = proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            # CPython's own start-up can lose it: a KeyboardInterrupt raised while the
            # site module runs a .pth file (the editable install's finder) becomes a
            # RuntimeError in a class's __set_name__, which site prints ("Error
            # processing line 1") and then goes on (fresh-clone CI, 2026-12-21); or it
            # lands in the import system's module-lock callback, which CPython prints
            # as "Exception ignored in: <function _get_module_lock.<locals>.cb" and
            # goes on (fresh-clone CI, Kilted, 2026-12-22). The process then runs as if
            # never signalled; a second SIGINT must stop it, and the first must be
            # shown to have been lost there, in CPython, not in our code.
            lost = True
            proc.send_signal(signal.SIGINT)
            code = proc.wait(timeout=30)
        err = proc.stderr.read().decode()
        if lost:
            in_cpython = "Error processing line" in err or (
                "Exception ignored in" in err and "<frozen importlib._bootstrap>" in err
            )
            assert in_cpython and "KeyboardInterrupt" in err, err
            assert not re.search(r'File "[^"]*precision_stage_ros/', err), err  # not ours
            assert code == 0 and "RCLError" not in err, (code, err)
            continue
        # Before rclpy is even imported, the interpreter's own start-up meets the signal
        # (KeyboardInterrupt, or "Fatal Python error: init_import_site" when it lands in
        # the site module: seen on a busy machine), as for any Python program. From
        # rclpy.init on, it is a clean exit 0 with nothing on stderr but ROS's log.
        assert "RCLError" not in err and "context is invalid" not in err, err
        assert not any(line.startswith("error: ") for line in err.splitlines()), err
        if code == 0:
            assert "Traceback" not in err, err
        else:
            assert "KeyboardInterrupt" in err or code == -signal.SIGINT, (code, err)

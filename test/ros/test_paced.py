"""pacing: realtime: the loop against the wall clock. What was applied when is in the
log, and the analysis tells it; a rate the machine cannot keep still ends, counted."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

pytest.importorskip("rclpy")

from precision_stage_ros.analysis.logs import open_run
from precision_stage_ros.analysis.replay import replay_controller
from precision_stage_ros.app.cli import main
from precision_stage_ros.io.topics import COMMAND, STAGE_TIMING, STATE

from .conftest import Nodes

pytestmark = pytest.mark.ros  # starts ROS 2 node processes


def paced_run(nodes: Nodes, log, rate_hz: float, duration_s: float, **stage) -> dict:
    shared = {"sample_rate_hz": rate_hz}
    nodes.start("logger", "logger", {"output_path": str(log)}, stderr=subprocess.PIPE)
    nodes.start("controller", "controller", shared, stderr=subprocess.PIPE)
    proc = nodes.start(
        "stage",
        "stage",
        {"duration_s": duration_s, "pacing": "realtime", **shared, **stage},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    for name, p in nodes.procs.items():
        assert p.wait(timeout=180) == 0, (name, p.stderr.read().decode()[-2000:])
    return json.loads(proc.stdout.read().splitlines()[-1])["summary"]


def applied(log):
    run = open_run(log)
    timing = run.series[STAGE_TIMING]
    k = timing.column("sample_index").astype(int)
    return run, k, timing.column("applied_sample").astype(int)


def test_what_was_applied_when_is_in_the_log(tmp_path, nodes, capsys):
    log = tmp_path / "paced.mcap"
    summary = paced_run(nodes, log, 1000.0, 0.5)
    assert summary["pacing"] == "realtime" and summary["samples"] == 500
    run, k, source = applied(log)
    assert list(k) == list(range(500))
    # Never a command from the future; with hold, never an older one than before.
    assert (source <= k).all() and (np.diff(source) >= 0).all()
    # The force the stage applied over each sample is the logged command it says.
    state, command = run.series[STATE], run.series[COMMAND]
    force_of = dict(zip(command.stamp_ns.tolist(), command.effort[:, 0].tolist()))
    stamps = dict(zip(range(500), state.stamp_ns.tolist()))
    for sample, j in zip(k, source):
        want = force_of[stamps[j]] if j >= 0 else 0.0
        assert state.effort[sample, 0] == want
    # The controller answered every sample it was sent: replay is exact.
    assert replay_controller(run).max_command_difference_n == 0.0
    assert main(["analyze", str(log), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    delay = report["timing"]["effective_delay"]
    assert delay["samples"] == 500
    assert sum(delay["delay_samples"].values()) + delay["no_command"] == 500
    assert delay["deadline_misses"] == summary["deadline_misses"] == int(np.sum(source != k))


def test_a_rate_it_cannot_keep_still_ends_and_counts(tmp_path, nodes, capsys):
    # 50 kHz: 20 us per sample, less than one publish costs here. The run ends; most
    # samples get an older command, or none (zero), and analyze says how many.
    log = tmp_path / "fast.mcap"
    summary = paced_run(nodes, log, 50_000.0, 0.04, late_command_policy="zero")
    assert summary["samples"] == 2000 and summary["deadline_misses"] > 0
    _, k, source = applied(log)
    assert (source <= k).all() and (source == -1).any()
    assert main(["analyze", str(log)]) == 0
    out = capsys.readouterr().out
    assert "effective delay (pacing realtime, 2000 samples)" in out
    assert f"{summary['deadline_misses']} deadline misses" in out


@pytest.mark.parametrize(
    "name, value, needle",
    [
        ("pacing", "fast", "pacing: value 'fast' is not one of lockstep, realtime"),
        (
            "late_command_policy",
            "skip",
            "late_command_policy: value 'skip' is not one of hold, zero",
        ),
    ],
)
def test_bad_pacing_is_one_line(nodes, name, value, needle):
    proc = nodes.start("stage", "stage", {name: value}, stderr=subprocess.PIPE)
    assert proc.wait(timeout=60) == 2
    err = proc.stderr.read().decode()
    assert err.startswith("error: ") and needle in err and err.count("\n") == 1, err

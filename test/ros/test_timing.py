"""Every sample's execution time in the log, analyze's figures of it, and /diagnostics."""

from __future__ import annotations

import json
import subprocess
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.signals import SignalHandlerOptions

from precision_stage_ros.analysis.logs import open_run
from precision_stage_ros.app.cli import main
from precision_stage_ros.io.topics import CONTROLLER_TIMING, STAGE_TIMING
from precision_stage_ros.ros.diagnostics import Window

from .conftest import Nodes

pytestmark = pytest.mark.ros  # starts ROS 2 node processes


def run(nodes: Nodes, log, duration_s: float, extra: dict | None = None) -> None:
    extra = extra or {}
    nodes.start("logger", "logger", {"output_path": str(log)}, stderr=subprocess.PIPE)
    nodes.start("controller", "controller", extra, stderr=subprocess.PIPE)
    nodes.start(
        "stage",
        "stage",
        {"duration_s": duration_s, **extra},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def wait(nodes: Nodes) -> None:
    for name, proc in nodes.procs.items():
        assert proc.wait(timeout=180) == 0, (name, proc.stderr.read().decode()[-2000:])


def test_every_sample_is_timed_and_diagnostics_say_so(tmp_path, nodes, capsys):
    log = tmp_path / "run.mcap"
    # A listener on /diagnostics in the test's domain, while the loop runs.
    context = rclpy.context.Context()
    rclpy.init(
        context=context,
        domain_id=int(nodes.env["ROS_DOMAIN_ID"]),
        signal_handler_options=SignalHandlerOptions.NO,
    )
    node = rclpy.create_node("diagnostics_listener", context=context)
    heard: list[DiagnosticArray] = []
    node.create_subscription(DiagnosticArray, "/diagnostics", heard.append, 100)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        run(nodes, log, 1.5)
        deadline = time.monotonic() + 180
        while any(p.poll() is None for p in nodes.procs.values()) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        wait(nodes)
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()

    n = 15_000
    logged = open_run(log)
    stage, controller = logged.series[STAGE_TIMING], logged.series[CONTROLLER_TIMING]
    assert list(stage.column("sample_index")) == list(range(n))
    assert list(controller.column("sample_index")) == list(range(n))
    round_trip = stage.column("round_trip_us")
    compute, write = controller.column("compute_us"), controller.column("write_us")
    # The stage's round trip holds the controller's compute: it happens between the
    # encoder sample's publish and the command's take. (Not always the whole write: the
    # call also delivers to the logger, and can end after the stage has the command;
    # seen here in 25 of 15 000 samples.)
    assert (round_trip >= compute).all()
    assert np.median(round_trip) >= np.median(compute + write)
    assert (compute > 0).all() and (write > 0).all() and (stage.column("integration_us") > 0).all()

    assert main(["analyze", str(log), "--json"]) == 0
    timing = json.loads(capsys.readouterr().out)["timing"]
    assert timing["period_us"] == 100.0
    for name, values in (("round_trip_us", round_trip), ("compute_us", compute)):
        figure = timing[name]
        assert figure["samples"] == n
        assert figure["median_us"] == pytest.approx(float(np.median(values)))
        assert figure["max_us"] == float(values.max())
        assert figure["over_period"] == pytest.approx(float(np.mean(values > 100.0)))
        assert figure["median_us"] <= figure["p99_us"] <= figure["p99_9_us"] <= figure["max_us"]

    # At 1 Hz from both nodes, in the standard message, with the figures named.
    statuses = [s for array in heard for s in array.status]
    names = {s.name.split(" (")[0] for s in statuses}
    assert names == {"precision_stage: stage", "precision_stage: controller"}, names
    controller_keys = {kv.key for s in statuses if "controller" in s.name for kv in s.values}
    assert {"compute p99 (us)", "command write p99 (us)", "fault latched"} <= controller_keys
    stage_keys = {kv.key for s in statuses if "stage" in s.name for kv in s.values}
    assert {"round trip median (us)", "commands late"} <= stage_keys
    assert all(s.level == b"\x00" for s in statuses)  # nothing went wrong


def test_without_timing_the_log_says_nothing_of_it(tmp_path, nodes, capsys):
    log = tmp_path / "run.mcap"
    run(nodes, log, 0.05, {"record_timing": False})
    wait(nodes)
    logged = open_run(log)
    assert STAGE_TIMING not in logged.series and CONTROLLER_TIMING not in logged.series
    assert main(["analyze", str(log)]) == 0
    assert "execution time" not in capsys.readouterr().out


def test_an_offline_log_has_no_timing(tmp_path, capsys):
    assert main(["simulate", "--mode", "fixed", "--mcap", str(tmp_path / "sim.mcap")]) == 0
    capsys.readouterr()
    assert main(["analyze", str(tmp_path / "sim.mcap"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["timing"] is None


def test_the_diagnostics_window():
    w = Window()
    add = w.add  # as the nodes bind it once
    for v in range(1, 101):  # 0.5 .. 99.5 us
        add(float(v) - 0.5)
    # numpy's percentiles, as analyze computes them: between the order statistics.
    assert w.percentile_us(0.5) == 50.0 and w.percentile_us(0.99) == pytest.approx(98.51)
    add(123_456.0)
    assert w.max_us == 123_456.0 and w.samples == 101
    assert w.summary("compute")["compute max (us)"] == "123456.0"
    w.reset()
    assert w.samples == 0 and np.isnan(w.percentile_us(0.5))
    assert w.summary("compute")["compute median (us)"] == "nan"  # the same keys
    add(7.0)  # the binding outlives the reset
    assert w.samples == 1 and w.percentile_us(0.99) == 7.0

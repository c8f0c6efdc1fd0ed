"""Run the three ROS nodes as separate processes and read the result back.

This module does not import rclpy: it starts the node executables, watches
the stage's progress lines, stops every process it started (by PID) on any
failure, and computes the metrics from the MCAP file the logger wrote.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Callable, Mapping, Sequence

import numpy as np

from .errors import ConfigError, LogError, OutputError, PipelineError
from .mcap_log import LoggedRun, read_log
from .analysis import status_metrics
from .metrics import DEFAULT_SETTLING_TIME_S, TrackingMetrics
from .modes import ControlMode

NODE_MODULES = {
    "stage": "precision_stage_ros.ros.stage_node",
    "controller": "precision_stage_ros.ros.controller_node",
    "logger": "precision_stage_ros.ros.logger_node",
}
from .topics import COMMAND, ENCODER, ESTIMATES, STATE, STATUS  # noqa: E402

Progress = Callable[[int, int], None]


def loopback_env(domain_id: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment of every node process: DDS on loopback, a private domain."""
    env = dict(os.environ if base is None else base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def default_domain_id() -> int:
    """ROS_DOMAIN_ID if set, else one derived from our PID (1..100)."""
    value = os.environ.get("ROS_DOMAIN_ID")
    if value:
        try:
            return int(value)
        except ValueError:
            raise PipelineError(f"ROS_DOMAIN_ID: value {value!r} is not an integer") from None
    return 1 + os.getpid() % 100


def node_command(node: str, params_file: Path,
                 overrides: Mapping[str, object] | None = None) -> list[str]:
    """argv for one node, as ``ros2 run precision_stage_ros <node>_node`` would get it."""
    argv = [sys.executable, "-m", NODE_MODULES[node], "--ros-args",
            "--params-file", str(params_file), "-p", "use_sim_time:=true"]
    for name, value in (overrides or {}).items():
        argv += ["-p", f"{name}:={_ros_arg(value)}"]
    return argv


def _ros_arg(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_ros_arg(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return str(value)


@dataclass(frozen=True, kw_only=True)
class PipelineRun:
    mode: ControlMode
    mcap: Path
    stage_summary: dict[str, Any]
    wall_s: float


class _Processes:
    """Processes this run started, stopped by PID only."""

    def __init__(self) -> None:
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.stderr: dict[str, IO[bytes]] = {}

    def start(self, name: str, argv: list[str], env: dict[str, str],
              stdout: int | None = None) -> subprocess.Popen[bytes]:
        err = tempfile.TemporaryFile()
        self.stderr[name] = err
        proc = subprocess.Popen(argv, env=env, stdout=stdout if stdout is not None
                                else subprocess.DEVNULL, stderr=err, stdin=subprocess.DEVNULL)
        self.procs[name] = proc
        return proc

    def stderr_tail(self, name: str, lines: int = 5) -> str:
        err = self.stderr[name]
        err.seek(0)
        text = err.read().decode(errors="replace").strip().splitlines()
        return " | ".join(text[-lines:])

    def stop_all(self, grace_s: float = 5.0) -> None:
        """SIGINT (a clean ROS shutdown), then SIGKILL whoever is still there."""
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + grace_s
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def close(self) -> None:
        for err in self.stderr.values():
            err.close()


def run_pipeline(*, params_file: Path, mode: ControlMode, mcap_path: Path, domain_id: int,
                 overrides: Mapping[str, Mapping[str, object]] | None = None,
                 progress: Progress | None = None, timeout_s: float = 600.0) -> PipelineRun:
    """One closed-loop run over DDS: logger, controller and stage, each a process."""
    overrides = overrides or {}
    env = loopback_env(domain_id)
    try:
        mcap_path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create {str(mcap_path.parent)!r}: {exc.strerror}") from None
    procs = _Processes()
    started = time.monotonic()
    summary: dict[str, Any] | None = None
    try:
        procs.start("logger", node_command("logger", params_file, {
            # benchmark's own output directory: each run replaces the last one's logs.
            "output_path": str(mcap_path), "overwrite": True,
            **overrides.get("logger", {})}), env)
        procs.start("controller", node_command("controller", params_file, {
            "mode": mode.value, **overrides.get("controller", {})}), env)
        stage = procs.start("stage", node_command("stage", params_file,
                                                  overrides.get("stage", {})), env,
                            stdout=subprocess.PIPE)
        assert stage.stdout is not None
        lines: queue.Queue[bytes | None] = queue.Queue()

        def read_stage(stream: IO[bytes]) -> None:
            for raw in stream:
                lines.put(raw)
            lines.put(None)

        threading.Thread(target=read_stage, args=(stage.stdout,), daemon=True).start()
        while True:
            try:
                raw = lines.get(timeout=0.1)
            except queue.Empty:
                raw = b""
                # A node that fails at start (a bad parameter, an unwritable log)
                # must not leave the others waiting for it until their timeouts.
                _raise_if_failed(procs, ("logger", "controller"))
                if time.monotonic() - started > timeout_s:
                    raise PipelineError(f"the run did not finish within {timeout_s:g} s")
            if raw is None:
                break
            try:
                line = json.loads(raw) if raw else {}
            except ValueError:
                continue
            if "progress" in line and progress is not None:
                progress(int(line["progress"]), int(line["samples"]))
            elif "summary" in line:
                summary = line["summary"]
        for name in ("stage", "controller", "logger"):
            proc = procs.procs[name]
            try:
                proc.wait(timeout=max(1.0, timeout_s - (time.monotonic() - started)))
            except subprocess.TimeoutExpired:
                raise PipelineError(f"{name} did not finish within {timeout_s:g} s") from None
        _raise_if_failed(procs, ("stage", "controller", "logger"))
        if summary is None:
            raise PipelineError(f"stage printed no summary: {procs.stderr_tail('stage')}")
    finally:
        procs.stop_all()
        procs.close()
    return PipelineRun(mode=mode, mcap=mcap_path, stage_summary=summary,
                       wall_s=time.monotonic() - started)


def _raise_if_failed(procs: _Processes, names: Sequence[str]) -> None:
    for name in names:
        code = procs.procs[name].poll()
        if code is not None and code != 0:
            tail = procs.stderr_tail(name) or "no output"
            # The node's own one-line error is the message; a user mistake stays exit 2.
            error = ConfigError if code == 2 else PipelineError
            raise error(f"{name} exited with code {code}: {tail.removeprefix('error: ')}")


# ----------------------------------------------------------------- metrics from a log


@dataclass(frozen=True, kw_only=True)
class LoggedResult:
    metrics: TrackingMetrics
    estimate_names: tuple[str, ...]
    final_estimates: tuple[float, ...]
    samples: int


def logged_result(run: LoggedRun, *,
                  settling_time_s: float = DEFAULT_SETTLING_TIME_S) -> LoggedResult:
    """The simulate-style metrics, computed from what the log holds."""
    status = run.joint_states(STATUS)
    estimates = run.joint_states(ESTIMATES)
    if len(status) == 0:
        raise LogError(f"log {str(run.path)!r} holds no {STATUS} messages")
    if "controller" in run.metadata:
        rate_hz = float(run.parameters("controller")["sample_rate_hz"])  # type: ignore[arg-type]
    else:
        dt_ns = np.diff(status.stamp_ns)
        rate_hz = 1e9 / float(np.median(dt_ns)) if dt_ns.size else 1.0
    metrics = status_metrics(status, dt_s=1.0 / rate_hz, settling_time_s=settling_time_s)
    return LoggedResult(metrics=metrics, estimate_names=estimates.names,
                        final_estimates=tuple(float(v) for v in estimates.position[-1]),
                        samples=len(status))


def read_result(path: Path, *, settling_time_s: float = DEFAULT_SETTLING_TIME_S
                ) -> tuple[LoggedRun, LoggedResult]:
    run = read_log(path, topics=(STATUS, COMMAND, ESTIMATES, ENCODER, STATE))
    # A benchmark run is lock-step and complete: one answer of each kind per sample.
    counts = {topic: run.counts.get(topic, 0) for topic in (STATUS, COMMAND, ESTIMATES)}
    if len(set(counts.values())) != 1:
        raise LogError(f"log {str(path)!r} is incomplete: {counts}")
    return run, logged_result(run, settling_time_s=settling_time_s)

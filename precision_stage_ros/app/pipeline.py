"""Run the three ROS nodes as separate processes and read the result back.

This module does not import rclpy: it starts the node executables, watches
the stage's progress lines, stops every process it started (by PID) on any
failure, and computes the metrics from the MCAP file the logger wrote.
"""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from ..errors import ConfigError, LogError, OutputError, PipelineError, PrecisionStageError
from ..io.mcap_log import LoggedRun, read_log
from ..model.metrics import DEFAULT_SETTLING_TIME_S
from ..params.config import load_scenario
from ..params.modes import ControlMode
from ..ros import shm

NODE_MODULES = {
    "stage": "precision_stage_ros.ros.stage_node",
    "controller": "precision_stage_ros.ros.controller_node",
    "logger": "precision_stage_ros.ros.logger_node",
}
from ..analysis.figures import RunFigures  # noqa: E402
from ..io.topics import (  # noqa: E402
    COMMAND,
    ENCODER,
    ESTIMATES,
    PER_SAMPLE_TOPICS,
    STATE,
    STATUS,
    TIMING_TOPICS,
)
from .ros_env import loopback_env  # noqa: E402

Progress = Callable[[int, int], None]


LOGGER_STOP_GRACE_S = 30.0
"""How long a stop waits for the logger to finish its file before killing it."""


def with_telemetry_batch(
    overrides: Mapping[str, Mapping[str, object]], samples: int
) -> dict[str, dict[str, object]]:
    """``overrides`` with the stage's and the controller's telemetry_batch_samples
    (``benchmark --telemetry-batch``; 1, the per-sample contract, adds nothing)."""
    out = {node: dict(values) for node, values in overrides.items()}
    if samples != 1:
        for node in ("stage", "controller"):
            out.setdefault(node, {})["telemetry_batch_samples"] = samples
    return out


def describe_placement(overrides: Mapping[str, Mapping[str, object]]) -> str:
    """What ``placement`` and ``with_telemetry_batch`` chose, in one line."""
    parts = []
    batch = 1
    for node, values in overrides.items():
        if "cpu_affinity" in values:
            cpus = ",".join(map(str, values["cpu_affinity"]))  # type: ignore[call-overload]
            spin = values.get("command_spin_us")
            parts.append(
                f"{node} on CPU {cpus}" + (f" (looks for commands {spin:g} us)" if spin else "")
            )
        batch = int(values.get("telemetry_batch_samples", batch))  # type: ignore[call-overload]
    text = ", ".join(parts) or "CPUs as started"
    return text + (f"; telemetry in batches of {batch} samples" if batch != 1 else "")


def node_command(
    node: str, params_file: Path, overrides: Mapping[str, object] | None = None
) -> list[str]:
    """argv for one node, as ``ros2 run precision_stage_ros <node>_node`` would get it."""
    argv = [
        sys.executable,
        "-m",
        NODE_MODULES[node],
        "--ros-args",
        "--params-file",
        str(params_file),
        "-p",
        "use_sim_time:=true",
    ]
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


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the benchmark process dies, however
    it dies (even SIGKILL), so that no node is left orphaned (Linux only)."""
    try:
        import ctypes

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


# How long a node that did not stop gets to print its stacks (faulthandler writes at once).
STACK_DUMP_S = 0.5


def main_thread_line(stderr_lines: list[str]) -> str:
    """The innermost frame of the main thread in a faulthandler dump ("File ..., line N
    in f"), the thread whose outermost frame is the module; "" when there is none."""
    blocks: list[list[str]] = []
    for line in stderr_lines:
        if "(most recent call first)" in line:
            blocks.append([])
        elif blocks and line.strip().startswith("File "):
            blocks[-1].append(line.strip())
    for frames in blocks:
        if frames and frames[-1].endswith("in <module>"):
            return frames[0]
    return ""


class _Processes:
    """Processes this run started, stopped by PID only."""

    def __init__(self, domain_id: int) -> None:
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.stderr: dict[str, IO[bytes]] = {}
        self.domain_id = domain_id
        self.shm_before = shm.fastdds_files()

    def start(
        self, name: str, argv: list[str], env: dict[str, str], stdout: int | None = None
    ) -> subprocess.Popen[bytes]:
        err = tempfile.TemporaryFile()  # noqa: SIM115 (kept open until the node is reaped)
        self.stderr[name] = err
        proc = subprocess.Popen(
            argv,
            env=env,
            stdout=stdout if stdout is not None else subprocess.DEVNULL,
            stderr=err,
            stdin=subprocess.DEVNULL,
            preexec_fn=_die_with_parent,
        )
        self.procs[name] = proc
        return proc

    def _stderr_lines(self, name: str) -> list[str]:
        err = self.stderr[name]
        err.seek(0)
        return err.read().decode(errors="replace").strip().splitlines()

    def stderr_tail(self, name: str, lines: int = 5) -> str:
        return " | ".join(self._stderr_lines(name)[-lines:])

    def error_line(self, name: str) -> str:
        """The node's own ``error:`` line (its last), else the end of its stderr."""
        text = self._stderr_lines(name)
        errors = [line for line in text if line.startswith("error: ")]
        return errors[-1] if errors else " | ".join(text[-3:])

    def stop_all(self, grace_s: float = 5.0) -> None:
        """SIGINT (a clean ROS shutdown), then SIGKILL whoever is still there. The
        logger gets LOGGER_STOP_GRACE_S: it records what is still in flight and writes
        the file's index and summary, and killing it would cut the log (seen: a 20 s run
        stopped by SIGTERM on a loaded machine, its logger killed after 5 s)."""
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        started = time.monotonic()
        for name, proc in self.procs.items():
            allowed_s = max(grace_s, LOGGER_STOP_GRACE_S) if name == "logger" else grace_s
            try:
                proc.wait(timeout=max(0.0, started + allowed_s - time.monotonic()))
            except subprocess.TimeoutExpired:
                # Where it was: the nodes print every thread's stack on SIGUSR1.
                proc.send_signal(signal.SIGUSR1)
                time.sleep(STACK_DUMP_S)
                proc.kill()
                proc.wait()
                where = main_thread_line(self._stderr_lines(name))
                print(
                    f"warning: {name} did not stop within {allowed_s:g} s of SIGINT; killed"
                    + (f" (it was at {where})" if where else ""),
                    file=sys.stderr,
                    flush=True,
                )
        # Every node has left: what Fast DDS left that nobody can use.
        shm.remove_orphaned_port_files()
        # A node that was killed, or crashed, could not remove its Fast DDS files.
        if any(proc.returncode is not None and proc.returncode < 0 for proc in self.procs.values()):
            removed = shm.remove_stale(self.shm_before, self.domain_id)
            if removed:
                print(
                    f"note: removed {len(removed)} Fast DDS file(s) a stopped node left in "
                    f"{shm.SHM}",
                    file=sys.stderr,
                    flush=True,
                )

    def close(self) -> None:
        for err in self.stderr.values():
            err.close()


MIN_REALTIME_FACTOR = 0.02
"""The slowest run the pipeline waits for: 50 times slower than real time (measured here:
0.10-0.55 at 10 kHz). A fixed 600 s ended a 10-minute scenario at 58 s of it once."""


def run_timeout_s(duration_s: float) -> float:
    """The whole run's time limit: start-up and the end's drain, then the scenario at
    MIN_REALTIME_FACTOR."""
    return 600.0 + duration_s / MIN_REALTIME_FACTOR


def _duration_s(params_file: Path, overrides: Mapping[str, Mapping[str, object]]) -> float:
    """The run's simulated duration, as the stage will read it; a params file or an
    override the stage will refuse is the stage's to report (with its own error line),
    so here it only falls back to the benchmark's."""
    duration = overrides.get("stage", {}).get("duration_s")
    if isinstance(duration, (int, float)) and duration > 0:
        return float(duration)
    try:
        return load_scenario(params_file).stage.duration_s
    except PrecisionStageError:
        return load_scenario().stage.duration_s


def run_pipeline(
    *,
    params_file: Path,
    mode: ControlMode,
    mcap_path: Path,
    domain_id: int,
    overrides: Mapping[str, Mapping[str, object]] | None = None,
    progress: Progress | None = None,
    timeout_s: float | None = None,
) -> PipelineRun:
    """One closed-loop run over DDS: logger, controller and stage, each a process.

    ``timeout_s``: how long the whole run may take (default: :func:`run_timeout_s` of
    the params file's scenario; a stalled node is noticed sooner by its peers'
    ``peer_timeout_s``)."""
    if timeout_s is None:
        timeout_s = run_timeout_s(_duration_s(params_file, overrides or {}))
    overrides = overrides or {}
    env = loopback_env(domain_id, fastdds_profile=True)
    try:
        mcap_path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create {str(mcap_path.parent)!r}: {exc.strerror}") from None
    procs = _Processes(domain_id)
    started = time.monotonic()
    summary: dict[str, Any] | None = None
    try:
        procs.start(
            "logger",
            node_command(
                "logger",
                params_file,
                {
                    # benchmark's own output directory: each run replaces the last one's logs.
                    "output_path": str(mcap_path),
                    "overwrite": True,
                    **overrides.get("logger", {}),
                },
            ),
            env,
        )
        procs.start(
            "controller",
            node_command(
                "controller", params_file, {"mode": mode.value, **overrides.get("controller", {})}
            ),
            env,
        )
        stage = procs.start(
            "stage",
            node_command("stage", params_file, overrides.get("stage", {})),
            env,
            stdout=subprocess.PIPE,
        )
        assert stage.stdout is not None
        lines: queue.Queue[bytes | None] = queue.Queue()

        def read_stage(stream: IO[bytes]) -> None:
            for raw in stream:
                lines.put(raw)
            lines.put(None)

        threading.Thread(target=read_stage, args=(stage.stdout,), daemon=True).start()
        stage_done = False
        while True:
            # Every process is watched: the first to fail ends the run at once with
            # its own error line, whichever it is (a stage refusing a parameter must
            # not leave the others waiting for it until their timeouts).
            _raise_if_failed(procs, ("stage", "controller", "logger"))
            if stage_done and all(p.poll() is not None for p in procs.procs.values()):
                break
            if time.monotonic() - started > timeout_s:
                waiting = [n for n, p in procs.procs.items() if p.poll() is None]
                raise PipelineError(
                    f"the run did not finish within {timeout_s:g} s "
                    f"(still running: {', '.join(waiting)})"
                )
            if stage_done:
                time.sleep(0.05)
                continue
            try:
                raw = lines.get(timeout=0.1)
            except queue.Empty:
                continue
            if raw is None:
                stage_done = True  # its stdout closed: it has exited or is exiting
                continue
            try:
                line = json.loads(raw) if raw else {}
            except ValueError:
                continue
            if "progress" in line and progress is not None:
                progress(int(line["progress"]), int(line["samples"]))
            elif "summary" in line:
                summary = line["summary"]
        if summary is None:
            raise PipelineError(f"stage printed no summary: {procs.stderr_tail('stage')}")
    finally:
        procs.stop_all()
        procs.close()
    return PipelineRun(
        mode=mode, mcap=mcap_path, stage_summary=summary, wall_s=time.monotonic() - started
    )


def _raise_if_failed(procs: _Processes, names: Sequence[str]) -> None:
    for name in names:
        code = procs.procs[name].poll()
        if code is not None and code != 0:
            tail = procs.error_line(name) or "no output"
            # The node's own one-line error is the message; a user mistake stays exit 2.
            error = ConfigError if code == 2 else PipelineError
            raise error(f"{name} exited with code {code}: {tail.removeprefix('error: ')}")


# ----------------------------------------------------------------- metrics from a log


def read_result(
    path: Path, *, expected_samples: int, settling_time_s: float = DEFAULT_SETTLING_TIME_S
) -> tuple[LoggedRun, RunFigures]:
    """The benchmark's figures from its log, which must be whole: every per-sample
    topic holds exactly the scenario's sample count (not merely as many as the
    others: two runs in one domain once made 11 933 of a 3 000-sample scenario)."""
    run = read_log(path, topics=(STATUS, COMMAND, ESTIMATES, ENCODER, STATE, *TIMING_TOPICS))
    counts = {topic: run.counts.get(topic, 0) for topic in PER_SAMPLE_TOPICS}
    if any(count != expected_samples for count in counts.values()):
        raise LogError(
            f"log {str(path)!r} does not hold the run's {expected_samples} samples "
            f"on every topic: {counts}"
        )
    record = run.run_record
    if not run.complete or record is None or not record.complete:
        why = run.problem or (
            record.reason if record is not None else "it has no record of how the run ended"
        )
        raise LogError(f"log {str(path)!r} is not a complete run: {why}")
    from ..analysis.figures import figures_of
    from ..analysis.report import analyze

    # The figures by analyze's one route: the measured and the true error, and what
    # was faulted, rejected, missed or unanswered (a stalled node's samples count).
    return run, figures_of(analyze(path, settling_time_s=settling_time_s))

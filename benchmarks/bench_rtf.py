"""The ROS loop's real-time factor beside its transport floor, same topology, same run.

For each mode, RUNS runs of the three nodes as `benchmark` starts them (its default
placement, or --cpus none), and RUNS runs of `../shared/tools/transport_floor.py`
(the topic contract's deliveries, no computation) with the same CPUs per role,
interleaved so that a machine whose speed drifts treats both alike. Prints the
median RTF of each (from the long runs), their ratio, and each process's CPU per
sample (user + system, from its rusage) with the overhead beyond the floor's role.
Start-up (imports, discovery) is taken out by running each twice, SHORT and 3 x SHORT
samples long: CPU per sample = (CPU(long) - CPU(short)) / (long - short).

    .venv/bin/python benchmarks/bench_rtf.py [--runs 3] [--cpus auto|none|S/C/L] [--mode both]
                                             [--telemetry-batch N]

The floor's processes block on every wait; where our stage has a CPU to itself (--cpus
0/1/1, or auto on three or more) it looks for each command for a while first
(command_spin_us), which the floor does not do.

Every process keeps DDS on loopback; each run takes a domain of its own.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from precision_stage_ros.app.pipeline import describe_placement, node_command, with_telemetry_batch
from precision_stage_ros.app.ros_env import DomainLease, loopback_env, placement
from precision_stage_ros.errors import ConfigError
from precision_stage_ros.params.config import default_params_file, load_scenario
from precision_stage_ros.params.modes import ControlMode

REPO = Path(__file__).resolve().parents[1]
FLOOR = REPO.parent / "shared" / "tools" / "transport_floor.py"
ROLES = ("logger", "controller", "stage")  # start order: readers first


def cpu_s(proc: subprocess.Popen[bytes]) -> float:
    _, _, usage = os.wait4(proc.pid, 0)
    proc.returncode = 0
    return usage.ru_utime + usage.ru_stime


def run_ours(
    mode: ControlMode, overrides: dict, samples: int, rate_hz: float
) -> tuple[float, dict[str, float]]:
    """(RTF, CPU seconds per process) of one run of ``samples`` samples; the stage's
    time looking for commands (command_spin_us) is counted apart, as ``looking``."""
    with DomainLease(None) as lease, tempfile.TemporaryDirectory() as tmp:
        env = loopback_env(lease.domain_id, fastdds_profile=True)  # as benchmark's nodes
        procs = {}
        for role in ROLES:
            extra = dict(overrides.get(role, {}))
            if role == "logger":
                extra["output_path"] = f"{tmp}/run.mcap"
            if role == "controller":
                extra["mode"] = mode.value
            if role == "stage":
                extra["duration_s"] = samples / rate_hz
            procs[role] = subprocess.Popen(
                node_command(role, default_params_file(), extra),
                env=env,
                stdout=subprocess.PIPE if role == "stage" else subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        summary = None
        assert procs["stage"].stdout is not None
        for line in procs["stage"].stdout:
            record = json.loads(line)
            summary = record.get("summary", summary)
        cpu = {role: cpu_s(proc) for role, proc in procs.items()}
        assert summary is not None, "the stage printed no summary"
        cpu["looking"] = float(summary.get("command_spin_s", 0.0))
        if summary["missed_samples"]:
            print(f"  note: {summary['missed_samples']} missed samples", file=sys.stderr)
        return float(summary["realtime_factor"]), cpu


def run_floor(overrides: dict, samples: int) -> tuple[float, dict[str, float]]:
    with DomainLease(None) as lease:
        env = loopback_env(lease.domain_id, fastdds_profile=True)  # the same transports
        for role in ROLES:
            cpus = overrides.get(role, {}).get("cpu_affinity")
            if cpus:
                env[f"FLOOR_CPUS_{role.upper()}"] = ",".join(map(str, cpus))
        procs = {
            role: subprocess.Popen(
                [sys.executable, str(FLOOR), str(samples)],
                env=dict(env, FLOOR_ROLE=role),
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
            )
            for role in ROLES
        }
        assert procs["stage"].stdout is not None
        rtf = float(procs["stage"].stdout.read().decode().strip().splitlines()[-1])
        cpu = {role: cpu_s(proc) for role, proc in procs.items()}
        return rtf, cpu


def per_sample_us(run, short: int) -> tuple[float, dict[str, float]]:
    """(RTF of the long run, CPU µs per sample with start-up taken out)."""
    _, cpu_short = run(short)
    rtf, cpu_long = run(3 * short)
    return rtf, {
        r: (cpu_long.get(r, 0.0) - cpu_short.get(r, 0.0)) / (2 * short) * 1e6
        for r in (*ROLES, "looking")
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--cpus", default="auto", metavar="auto|none|S/C/L")
    parser.add_argument("--mode", choices=("fixed", "adaptive", "both"), default="both")
    parser.add_argument(
        "--telemetry-batch",
        type=int,
        default=1,
        metavar="N",
        help="our nodes with telemetry_batch_samples N (the lean profile); the floor "
        "keeps the per-sample contract",
    )
    args = parser.parse_args()
    if not FLOOR.exists():
        print(f"error: the transport floor tool is not at {FLOOR}", file=sys.stderr)
        return 2
    stage = load_scenario().stage
    samples, rate_hz = stage.samples, stage.sample_rate_hz
    try:
        overrides = with_telemetry_batch(placement(args.cpus), args.telemetry_batch)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(
        f"placement: {describe_placement(overrides)}; {samples} and {3 * samples} samples "
        f"per run; {args.runs} runs each"
    )
    modes = [ControlMode(args.mode)] if args.mode != "both" else list(ControlMode)
    floor_rtf: list[float] = []
    floor_cpu: list[dict[str, float]] = []
    for mode in modes:
        rtfs, cpus = [], []
        for _ in range(args.runs):
            rtf, cpu = per_sample_us(lambda n, m=mode: run_ours(m, overrides, n, rate_hz), samples)
            rtfs.append(rtf)
            cpus.append(cpu)
            rtf, cpu = per_sample_us(lambda n: run_floor(overrides, n), samples)
            floor_rtf.append(rtf)
            floor_cpu.append(cpu)
        ours, floor = statistics.median(rtfs), statistics.median(floor_rtf)
        runs = ", ".join(f"{r:.3f}" for r in rtfs)
        print(
            f"{mode.value:>8s}: RTF median {ours:.3f} (runs {runs}); "
            f"floor median {floor:.3f}; {ours / floor:.2f} of the floor"
        )
        for role in ROLES:
            mine = statistics.median(c[role] for c in cpus)
            base = statistics.median(c[role] for c in floor_cpu)
            looking = statistics.median(c["looking"] for c in cpus) if role == "stage" else 0
            print(
                f"          {role:>10s}: {mine:6.0f} us CPU per sample, floor {base:6.0f} us, "
                f"overhead {mine - base:+6.0f} us"
                + (
                    # Wall time: while it looks it yields, and Fast DDS's threads of
                    # the same process run then, so it is not all the stage's own CPU.
                    f" (looking for commands {looking:.0f} us per sample, wall time)"
                    if looking
                    else ""
                )
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

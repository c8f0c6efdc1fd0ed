"""Memory over a long run, and of the analysis of its log (issue 13).

1. The ROS loop: `precision-stage benchmark --mode adaptive` of --duration simulated
   seconds (default 600: 6 million samples), the resident memory of the stage, the
   controller and the logger sampled every --every seconds of wall time, printed as a
   table with each node's growth after the first minute; the log's size per minute.
2. The commands on that log and on an excited one of the same length (`simulate
   --mcap`): `analyze`, `check`, `compare`, `replay` and `frf`, each in a process of
   its own, with its peak resident memory and its time.

    .venv/bin/python benchmarks/bench_memory.py [--duration 600] [--every 10]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
NODES = ("stage_node", "controller_node", "logger_node")


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def node_pids(parent: int) -> dict[str, int]:
    """The benchmark's node processes (its children, by their command line)."""
    found: dict[str, int] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, ValueError, IndexError):
            continue
        if ppid != parent:
            continue
        for node in NODES:
            if node in cmdline:
                found[node] = int(entry.name)
    return found


def run_loop(duration_s: float, every_s: float, out: Path) -> None:
    document = yaml.safe_load((REPO / "config" / "benchmark.yaml").read_text())
    document["stage"]["ros__parameters"]["duration_s"] = duration_s
    params = out / "long.yaml"
    params.write_text(yaml.safe_dump(document))
    argv = [sys.executable, "-m", "precision_stage_ros", "benchmark", "--mode", "adaptive"]
    argv += ["--params-file", str(params), "--output-dir", str(out / "logs"), "--json"]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    errors = (out / "benchmark.err").open("w")
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=errors, env=env)
    rows: list[tuple[float, dict[str, float]]] = []
    start = time.monotonic()
    stop = threading.Event()

    def sample() -> None:
        pids: dict[str, int] = {}
        while not stop.is_set():
            if len(pids) < len(NODES):
                pids.update(node_pids(proc.pid))
            now = {n: rss_mb(p) for n, p in pids.items()}
            if now and all(v is not None for v in now.values()):
                t = time.monotonic() - start
                rows.append((t, {n: v for n, v in now.items() if v}))
                # As it goes: a run stopped early still leaves its figures.
                print(
                    f"  {t:7.0f} " + " ".join(f"{now.get(n) or float('nan'):16.1f}" for n in NODES),
                    flush=True,
                )
            stop.wait(every_s)

    print(f"ROS loop, {duration_s:g} s simulated: resident MB", flush=True)
    print(f"  {'wall s':>7s} " + " ".join(f"{n:>16s}" for n in NODES), flush=True)
    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    stdout, _ = proc.communicate()
    stop.set()
    sampler.join()
    errors.close()
    print(f"  (benchmark exit {proc.returncode})")
    if proc.returncode:
        print("  " + (out / "benchmark.err").read_text().strip().splitlines()[-1])
    settled = [values for t, values in rows if t >= 60.0] or [v for _, v in rows]
    if settled:
        growth = {n: settled[-1].get(n, 0.0) - settled[0].get(n, 0.0) for n in NODES}
        print(
            "  growth after the first minute: "
            + ", ".join(f"{n} {g:+.1f} MB" for n, g in growth.items())
        )
    log = out / "logs" / "adaptive.mcap"
    if log.exists():
        size_mb = log.stat().st_size / 1e6
        print(
            f"  log: {size_mb:.0f} MB, {size_mb / (duration_s / 60.0):.1f} MB per simulated minute"
        )


def timed(argv: list[str]) -> tuple[float, float, int]:
    """(peak resident MB, wall s, exit code) of one command in a process of its own
    (its own rusage, from wait4)."""
    t0 = time.monotonic()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.monotonic() - t0
    code = os.waitstatus_to_exitcode(status)
    if code:
        assert proc.stderr is not None
        print(f"    ({' '.join(argv[3:5])}: {proc.stderr.read().decode().strip()[-200:]})")
    return usage.ru_maxrss / 1024.0, wall, code


def run_commands(duration_s: float, out: Path, loop_log: Path | None) -> None:
    cli = [sys.executable, "-m", "precision_stage_ros"]
    benchmark_log = out / "simulated.mcap"
    excited_log = out / "excited.mcap"
    subprocess.run(
        [*cli, "simulate", "--mode", "adaptive", "--set", f"stage.duration_s={duration_s}",
         "--mcap", str(benchmark_log)],
        check=True, stdout=subprocess.DEVNULL,
    )  # fmt: skip
    subprocess.run(
        [*cli, "simulate", "--mode", "fixed", "--params-file",
         str(REPO / "config" / "flexible_stage.yaml"), "--set", f"stage.duration_s={duration_s}",
         "--mcap", str(excited_log)],
        check=True, stdout=subprocess.DEVNULL,
    )  # fmt: skip
    spec = str(REPO / "config" / "acceptance.yaml")
    logs = [("simulated", benchmark_log)]
    if loop_log is not None and loop_log.exists():
        logs.insert(0, ("ROS loop", loop_log))
    print(f"commands on {duration_s:g} s logs: peak resident MB, wall s")
    for label, log in logs:
        size = log.stat().st_size / 1e6
        for name, argv in (
            ("analyze", [*cli, "analyze", str(log)]),
            ("check", [*cli, "check", str(log), "--spec", spec]),
            ("compare", [*cli, "compare", str(log), str(log)]),
            ("replay", [*cli, "replay", str(log)]),
        ):
            peak, wall, code = timed(argv)
            print(
                f"  {label:>9s} ({size:5.0f} MB) {name:<8s} {peak:7.0f} MB {wall:7.1f} s "
                f"(exit {code})"
            )
    peak, wall, code = timed([*cli, "frf", str(excited_log)])
    size = excited_log.stat().st_size / 1e6
    print(
        f"  {'excited':>9s} ({size:5.0f} MB) {'frf':<8s} {peak:7.0f} MB {wall:7.1f} s (exit {code})"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=600.0, help="simulated seconds")
    parser.add_argument("--every", type=float, default=10.0, help="RSS sample period, wall s")
    parser.add_argument("--skip-loop", action="store_true", help="only the commands")
    parser.add_argument("--skip-commands", action="store_true", help="only the loop")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        if not args.skip_loop:
            run_loop(args.duration, args.every, out)
        if not args.skip_commands:
            run_commands(args.duration, out, out / "logs" / "adaptive.mcap")
    return 0


if __name__ == "__main__":
    sys.exit(main())

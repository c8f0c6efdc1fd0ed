"""What timing every sample costs, and the controller's compute time (issue 10).

1. In process: the controller's per-sample instrumentation alone (three clock reads,
   two histogram increments, the timing record encoded and appended to its batch)
   against the same loop without it, per sample, best of N.
2. Through ROS: `precision-stage benchmark --mode adaptive` with the timing recorded and
   with `record_timing: false` on both nodes, interleaved (this machine's speed drifts),
   printing each run's real-time factor and, where recorded, the controller's compute
   and write (median, p99).

    .venv/bin/python benchmarks/bench_timing.py [--runs 3]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]


def instrumentation_us(samples: int = 200_000, repeat: int = 5) -> tuple[float, float]:
    """(µs per sample with the instrumentation, without), best of ``repeat``."""
    from precision_stage_ros.io.batch import Batcher
    from precision_stage_ros.io.cdr import make_record
    from precision_stage_ros.io.messages import ControllerTimingRecord, message_shapes
    from precision_stage_ros.io.topics import CONTROLLER_TIMING_TOPIC
    from precision_stage_ros.ros.diagnostics import Window

    shapes = message_shapes(("a",))
    encode = shapes.controller_timing
    batcher = Batcher(100, (CONTROLLER_TIMING_TOPIC,), lambda _data: None)
    send = batcher.sender(CONTROLLER_TIMING_TOPIC)
    clock = time.perf_counter_ns
    computes, writes = Window(), Window()
    add_compute, add_write = computes.add, writes.add

    def timed() -> float:
        computes.reset()  # as the node does every second
        writes.reset()
        t0 = time.perf_counter()
        for k in range(samples):
            taken = clock()
            ready = clock()
            written = clock()
            compute_us, write_us = (ready - taken) / 1e3, (written - ready) / 1e3
            add_compute(compute_us)
            add_write(write_us)
            send(encode(k, make_record(ControllerTimingRecord, (k, compute_us, write_us)).vector()))
        return (time.perf_counter() - t0) / samples * 1e6

    def bare() -> float:
        t0 = time.perf_counter()
        for _k in range(samples):
            pass
        return (time.perf_counter() - t0) / samples * 1e6

    return min(timed() for _ in range(repeat)), min(bare() for _ in range(repeat))


def benchmark(params_file: Path | None, out: Path, extra: tuple[str, ...] = ()) -> dict:
    """One `precision-stage benchmark --mode adaptive`'s JSON (bench_viewer's too)."""
    argv = [sys.executable, "-m", "precision_stage_ros", "benchmark", "--mode", "adaptive"]
    argv += ["--json", "--output-dir", str(out), *extra]
    if params_file is not None:
        argv += ["--params-file", str(params_file)]
    done = subprocess.run(argv, check=True, capture_output=True, text=True)
    return json.loads(done.stdout)["adaptive"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    with_us, without_us = instrumentation_us()
    print(
        f"controller instrumentation in process: {with_us - without_us:.2f} us per sample "
        f"(loop with it {with_us:.2f} us, without {without_us:.2f} us)"
    )
    with tempfile.TemporaryDirectory() as tmp:
        document = yaml.safe_load((REPO / "config" / "benchmark.yaml").read_text())
        for node in ("stage", "controller"):
            document.setdefault(node, {}).setdefault("ros__parameters", {})["record_timing"] = False
        off = Path(tmp) / "no_timing.yaml"
        off.write_text(yaml.safe_dump(document))
        for i in range(args.runs):
            for label, params in (("timed", None), ("not timed", off)):
                part = benchmark(params, Path(tmp) / f"{label}-{i}")
                line = f"run {i + 1} {label:>9s}: RTF {part['realtime_factor']:.3f}"
                timing = part.get("timing")
                if timing:
                    c, w = timing["compute_us"], timing["write_us"]
                    line += (
                        f", controller compute median {c['median_us']:.1f} us p99 "
                        f"{c['p99_us']:.1f} us, write median {w['median_us']:.1f} us p99 "
                        f"{w['p99_us']:.1f} us"
                    )
                print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

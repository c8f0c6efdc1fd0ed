"""Two checkouts of this repository, interleaved on one machine: the figures a change
to the equations or the code generator must not make worse (issue 28).

- ``simulate --mode both``: the whole process (start-up, generation, both runs);
- the node's per-sample CPU: the objects the stage and controller nodes run (Plant,
  Encoder, SupervisedController), one sample each, without ROS, for the benchmark and
  for the flexible stage (a second run in the process: the steady cost); and the first
  run's extra CPU, the objects' set-up (writing their functions out);
- the batch kernel's runs/s on the 2 s benchmark, compiled (compile excluded).

Each figure is measured A, B, A, B, … in one run (the machine's speed drifts), and the
median of each and their ratio B/A are printed.

    .venv/bin/python benchmarks/bench_trees.py OLD_CHECKOUT NEW_CHECKOUT [--rounds N]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

SIMULATE = (
    "import sys; sys.path.insert(0, sys.argv[1]); from precision_stage_ros.app.cli import main; "
    "sys.exit(main(['simulate', '--mode', 'both']))"
)
PROBE = r"""
import sys, time
sys.path.insert(0, sys.argv[1])
what = sys.argv[2]
from precision_stage_ros.params.config import load_scenario
if what == "node":
    from precision_stage_ros.evaluate.simulation import simulate
    for config in ("config/benchmark.yaml", "config/flexible_stage.yaml"):
        scenario = load_scenario(sys.argv[1] + "/" + config)
        cpu = []
        for _ in range(2):  # the first writes the functions out; the second is the steady cost
            start = time.process_time()
            trace = simulate(scenario.stage, scenario.controller, fast=False)
            cpu.append(time.process_time() - start)
        print(config, 1e6 * cpu[1] / len(trace.error_m), 1e3 * (cpu[0] - cpu[1]))
elif what == "batch":
    import dataclasses
    from precision_stage_ros.evaluate.batch import simulate_batch
    scenario = load_scenario()
    stage = dataclasses.replace(scenario.stage, duration_s=2.0)
    runs = [
        (dataclasses.replace(stage, mass_kg=0.5 + 0.001 * i), scenario.controller)
        for i in range(200)
    ]
    simulate_batch(runs[:2])  # compile
    start = time.perf_counter()
    simulate_batch(runs)
    print("batch", len(runs) / (time.perf_counter() - start))
"""


def run(args: list[str], cwd: Path) -> str:
    return subprocess.run(args, cwd=cwd, check=True, capture_output=True, text=True).stdout


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    python = sys.executable
    figures: dict[tuple[str, str], list[float]] = {}
    for _ in range(args.rounds):
        for label, tree in (("A", args.old), ("B", args.new)):
            start = time.perf_counter()
            run([python, "-c", SIMULATE, str(tree)], tree)
            figures.setdefault(("simulate --mode both, s", label), []).append(
                time.perf_counter() - start
            )
            for line in run([python, "-c", PROBE, str(tree), "node"], tree).splitlines():
                config, per_sample, first = line.split()
                figures.setdefault((f"node CPU per sample, µs ({config})", label), []).append(
                    float(per_sample)
                )
                figures.setdefault((f"objects' set-up, ms ({config})", label), []).append(
                    float(first)
                )
            value = run([python, "-c", PROBE, str(tree), "batch"], tree).split()[1]
            figures.setdefault(("batch kernel, runs/s", label), []).append(float(value))
    names = sorted(
        {name for name, _ in figures}, key=list(dict.fromkeys(n for n, _ in figures)).index
    )
    print(f"{'figure':58} {'A (old)':>10} {'B (new)':>10} {'B/A':>6}   spread A, B")
    for name in names:
        a, b = figures[(name, "A")], figures[(name, "B")]
        ma, mb = statistics.median(a), statistics.median(b)
        print(
            f"{name:58} {ma:10.4g} {mb:10.4g} {mb / ma:6.3f}   "
            f"{min(a):.4g}-{max(a):.4g}, {min(b):.4g}-{max(b):.4g}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

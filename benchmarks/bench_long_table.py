"""A long scenario's shared terms filled a block at a time, against none (issue 29).

A scenario too long for its whole table of shared terms (over ``batch.TABLE_BYTES``)
has it filled :data:`batch.TABLE_BLOCK` samples at a time by each pair of lanes. This
runs a few such scenarios of the benchmark (the mass varies; the reference, noise and
disturbance are shared) both ways in one process, A (``shared=()``: every term per
scenario) and B (the block table), A, B, A, B, … (the machine's speed drifts), checks
that both give the same bits, and prints the medians and B/A. The time is
``simulate_batch``'s whole: the kernel and its outputs (49 bytes a sample a run).

    .venv/bin/python benchmarks/bench_long_table.py [--duration-s 300] [--runs 4] [--rounds 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import numpy as np

from precision_stage_ros.evaluate import batch
from precision_stage_ros.params.config import load_scenario


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=300.0)
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    scenario = load_scenario()
    stage = dataclasses.replace(scenario.stage, duration_s=args.duration_s)
    runs = [
        (dataclasses.replace(stage, mass_kg=0.5 + 0.01 * i), scenario.controller)
        for i in range(args.runs)
    ]
    (structure,) = batch.kernel_structures(runs, None)
    whole_mb = structure.samples * structure.terms * 8 / 2**20
    print(
        f"{args.runs} runs of {stage.samples} samples; {structure.terms} shared terms, a whole "
        f"table {whole_mb:.0f} MB, a block {structure.table_rows} rows "
        f"({structure.table_rows * structure.terms * 8 / 1024:.0f} kB)"
    )
    if not structure.block:
        print("the whole table fits (batch.TABLE_BYTES): nothing to compare")
        return 1
    ways = {"A: no table": (), "B: block table": None}
    for shared in ways.values():  # compile both kernels (or load them)
        batch.simulate_batch(runs[:2], shared=shared)
    seconds: dict[str, list[float]] = {name: [] for name in ways}
    results = {}
    for _ in range(args.rounds):
        for name, shared in ways.items():
            start = time.perf_counter()
            results[name] = batch.simulate_batch(runs, shared=shared)
            seconds[name].append(time.perf_counter() - start)
    a, b = results.values()
    same = all(
        np.array_equal(x.error_m, y.error_m) and x.final_estimates == y.final_estimates
        for x, y in zip(a, b)
    )
    for name, values in seconds.items():
        median = statistics.median(values)
        rounds = ", ".join(f"{v:.2f}" for v in values)
        print(f"{name}: {median:.2f} s ({args.runs / median:.1f} runs/s; rounds {rounds} s)")
    ratio = statistics.median(seconds["B: block table"]) / statistics.median(seconds["A: no table"])
    print(f"B/A {ratio:.2f}; the same bits: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""``sweep --samples 400`` (800 runs of the 2 s benchmark) as a user runs it, two
checkouts interleaved on one machine (issue 29): the whole command's wall time, warm
(the kernel cache filled by an earlier call) and cold (an empty cache: numba compiles).

Each round runs A warm, B warm, A cold, B cold, each in a fresh process with its own
cache directory; the medians and runs/s are printed. The machines drift: only the
interleaved ratio means anything.

    .venv/bin/python benchmarks/bench_sweep.py OLD_CHECKOUT NEW_CHECKOUT [--rounds N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SWEEP = (
    "import sys; sys.path.insert(0, sys.argv[1]); from precision_stage_ros.app.cli import main; "
    "sys.exit(main(sys.argv[2:]))"
)
SAMPLES = 400
ARGS = [
    "sweep",
    "--samples",
    str(SAMPLES),
    "--distribution",
    "stage.mass_kg=uniform(0.4,0.8)",
    "--no-plot",
    "--overwrite",
]


def timed(tree: Path, cache: Path, out: Path) -> float:
    env = {**os.environ, "PRECISION_STAGE_CACHE": str(cache)}
    # A user's interpreter keeps the bytecode of what it imports; with
    # PYTHONDONTWRITEBYTECODE set, every call compiled some 660 modules (numba, scipy,
    # numpy) from source again: 0.76 s of a 1.4 s `sweep --samples 2` (cProfile,
    # 2026-12-24). The warm-up call below writes it for both trees.
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", SWEEP, str(tree), *ARGS, "--out", str(out)],
        env=env,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    trees = {"A (old)": args.old.resolve(), "B (new)": args.new.resolve()}
    figures: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        warm = {name: root / f"warm-{i}" for i, name in enumerate(trees)}
        for name, tree in trees.items():  # fill each warm cache (and the bytecode) once
            timed(tree, warm[name], root / "out")
        for r in range(args.rounds):
            for kind in ("warm", "cold"):
                for i, (name, tree) in enumerate(trees.items()):
                    cache = warm[name] if kind == "warm" else root / f"cold-{r}-{i}"
                    seconds = timed(tree, cache, root / "out")
                    figures.setdefault(f"{kind} {name}", []).append(seconds)
    runs = 2 * SAMPLES
    print(f"sweep --samples {SAMPLES} (800 runs), whole command, {args.rounds} rounds:")
    for label, values in figures.items():
        median = statistics.median(values)
        shown = ", ".join(f"{v:.2f}" for v in values)
        print(f"  {label:<14s} median {median:6.2f} s = {runs / median:6.0f} runs/s  ({shown})")
    for kind in ("warm", "cold"):
        a, b = (statistics.median(figures[f"{kind} {n}"]) for n in trees)
        print(f"  {kind}: B/A time {b / a:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

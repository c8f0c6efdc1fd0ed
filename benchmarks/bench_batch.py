"""Throughput of batch simulation (issue 12) against the lesson's C++ program.

Compiles the lesson's C++ program (extracted from shared/reference into a
temporary directory, g++ -O2) and times it, best of N: it runs both modes of the
2 s benchmark and writes its CSV, so a run is half its time. Then times, on the
same machine in the same script run:

- the batch kernel (evaluate/batch.py) in one process: simulation only, and with
  each run's acceptance figures (what a sweep computes per run); and in two forked
  processes at once (issue 29's goal: 1,000 runs/s on two cores);
- ``precision-stage sweep`` end to end with --workers 1 and 2 (plan, workers,
  figures, outputs), as a user runs it a second time: its kernel cache and bytecode
  written by a first call.

Every scenario is the 2 s benchmark (20 000 samples) with its mass varied.

    .venv/bin/python benchmarks/bench_batch.py [--runs N] [--repeat N]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LESSON = REPO.parent / "shared" / "reference" / "adaptive-control-precision-motion-lesson.txt"


def extract_cpp(lesson: Path, dest: Path) -> Path:
    lines = lesson.read_text(encoding="utf-8").splitlines()
    start = next(i for i, line in enumerate(lines) if line.strip() == "Chapter25_Lesson4.cpp")
    end = next(i for i, line in enumerate(lines) if line.startswith("12. Java Implementation"))
    body = lines[start + 1 : end]
    first = next(i for i, line in enumerate(body) if line.startswith("//"))
    path = dest / "Chapter25_Lesson4.cpp"
    path.write_text("\n".join(body[first:]) + "\n", encoding="utf-8")
    return path


def time_cpp(lesson: Path, repeat: int) -> tuple[float, str] | None:
    compiler = shutil.which("g++")
    if compiler is None or not lesson.exists():
        return None
    with tempfile.TemporaryDirectory() as tmp:
        source = extract_cpp(lesson, Path(tmp))
        binary = Path(tmp) / "lesson"
        subprocess.run(
            [compiler, "-O2", "-std=c++17", str(source), "-o", str(binary)],
            check=True,
            capture_output=True,
        )
        best, out = float("inf"), ""
        for _ in range(repeat):
            t0 = time.perf_counter()
            proc = subprocess.run(
                [str(binary)], cwd=tmp, capture_output=True, text=True, check=True
            )
            best = min(best, time.perf_counter() - t0)
            out = proc.stdout
        return best / 2.0, out  # both modes per process


def scenarios(runs: int):
    from precision_stage_ros.params.config import load_scenario

    base = load_scenario()
    return [
        (replace(base.stage, mass_kg=0.45 + 0.5 * i / max(runs - 1, 1)), base.controller)
        for i in range(runs)
    ]


def time_kernel(runs: int, repeat: int) -> tuple[float, float]:
    """(runs/s simulation only, runs/s with the acceptance figures), one process. The
    second is the sweep command's own path: its plan of ``runs`` masses (adaptive) and
    the chunks of its rounds (app/sweep._round_chunks), each through run_chunk."""
    from precision_stage_ros.analysis.sweep import run_chunk
    from precision_stage_ros.app.cli import build_parser
    from precision_stage_ros.app.sweep import _round_chunks, build_plan
    from precision_stage_ros.evaluate.batch import simulate_batch

    pairs = scenarios(runs)
    simulate_batch(pairs[:1])  # compile
    argv = ["sweep", "--vary", f"stage.mass_kg=0.45:0.95:{runs}", "--mode", "adaptive"]
    plan = build_plan(build_parser().parse_args(argv))
    best_sim = best_all = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for i in range(0, runs, 32):
            simulate_batch(pairs[i : i + 32])
        best_sim = min(best_sim, time.perf_counter() - t0)
        t0 = time.perf_counter()
        for _part, chunk_list in _round_chunks(plan, growing=False):
            for chunk in chunk_list:
                run_chunk(chunk)
        best_all = min(best_all, time.perf_counter() - t0)
    return runs / best_sim, runs / best_all


def _simulate_half(bounds: tuple[int, int]) -> int:
    from precision_stage_ros.evaluate.batch import simulate_batch

    pairs = scenarios(bounds[1])[bounds[0] :]
    for i in range(0, len(pairs), 32):
        simulate_batch(pairs[i : i + 32])
    return len(pairs)


def time_kernel_two(runs: int, repeat: int) -> float:
    """Runs/s of the batch kernel in two forked processes at once, each half of the
    runs (simulation only; the kernel compiled and loaded before the fork)."""
    import multiprocessing

    from precision_stage_ros.evaluate.batch import simulate_batch

    simulate_batch(scenarios(1))  # compiled or loaded in the parent, which both fork
    best = float("inf")
    with multiprocessing.get_context("fork").Pool(2) as pool:
        pool.map(_simulate_half, [(0, 2), (2, 4)])  # the workers' own first call
        for _ in range(repeat):
            t0 = time.perf_counter()
            done = sum(pool.map(_simulate_half, [(0, runs // 2), (runs // 2, runs)]))
            best = min(best, time.perf_counter() - t0)
    return done / best


def time_sweep(runs: int, workers: int) -> float:
    """Wall time of ``precision-stage sweep`` over runs/2 masses, both modes."""
    with tempfile.TemporaryDirectory() as tmp:
        argv = [
            sys.executable,
            "-m",
            "precision_stage_ros",
            "sweep",
            "--vary",
            f"stage.mass_kg=0.45:0.95:{runs // 2}",
            "--out",
            tmp,
            "--overwrite",
            "--no-plot",
            "--workers",
            str(workers),
        ]
        # A user's interpreter keeps the bytecode it compiled: without it (the variable
        # set), each call compiled numba's, scipy's and numpy's modules again, 0.76 s.
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        subprocess.run(argv, check=True, capture_output=True, env=env)  # bytecode, kernel
        t0 = time.perf_counter()
        subprocess.run(argv, check=True, capture_output=True, env=env)
        return time.perf_counter() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--lesson", type=Path, default=LESSON)
    args = parser.parse_args()
    print(f"machine: {os.cpu_count()} CPUs; {args.runs} runs of the 2 s benchmark each")
    cpp = time_cpp(args.lesson, args.repeat)
    if cpp is None:
        print("lesson's C++ program: not timed (no g++ or no lesson)")
    else:
        per_run, out = cpp
        table = [line for line in out.splitlines() if "RMS" in line]
        print(
            f"lesson's C++ program (g++ -O2, one core): {1e3 * per_run:.2f} ms per run "
            f"= {1 / per_run:.0f} runs/s (best of {args.repeat}, CSV writing included)"
        )
        for line in table:
            print(f"    {line}")
    sim, with_figures = time_kernel(args.runs, args.repeat)
    print(f"batch kernel, one process, simulation only: {sim:.0f} runs/s")
    print(f"batch kernel, one process, with the acceptance figures: {with_figures:.0f} runs/s")
    two = time_kernel_two(args.runs, args.repeat)
    print(f"batch kernel, two processes at once, simulation only: {two:.0f} runs/s")
    for workers in (1, 2):
        wall = time_sweep(args.runs, workers)
        print(
            f"precision-stage sweep --workers {workers}, end to end ({args.runs} runs, "
            f"start-up included, warm kernel cache): {wall:.2f} s = {args.runs / wall:.0f} runs/s"
        )
    if cpp is not None:
        # Issue 29's bar, 500 runs/s a core, was set when the kernel ran 312 runs/s
        # beside this C++ program's 42 (2026-12-20): 11.9 times it, where the
        # machines' speed drifts (the C++ program has run at 17 to 60 runs/s here).
        print(
            f"the kernel: {sim * cpp[0]:.1f}x the C++ program in this run, one process; "
            f"issue 29's bar 500 runs/s a core = 11.9x it on 2026-12-20, goal 1,000 on two"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Time `precision-stage simulate --mode both` against the lesson's Python program.

The lesson's program is extracted from shared/reference into a temporary
directory at run time (it is never part of this repository), and both are
run as fresh processes, best of N, so both pay for interpreter start-up and
the numpy import. The script checks that both print the same table.

    .venv/bin/python benchmarks/bench_simulate.py [--repeat N] [--lesson PATH]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LESSON = REPO.parent / "shared" / "reference" / "adaptive-control-precision-motion-lesson.txt"


def extract_reference_program(lesson: Path, dest: Path) -> Path:
    lines = lesson.read_text(encoding="utf-8").splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith('"""Chapter 25'))
    end = next(i for i, line in enumerate(lines) if line.startswith("11. C++ Implementation"))
    path = dest / "lesson_reference.py"
    path.write_text("\n".join(lines[start:end]) + "\n", encoding="utf-8")
    return path


def best_time(cmd: list[str], cwd: Path, repeat: int) -> tuple[float, str]:
    best = float("inf")
    out = ""
    for _ in range(repeat):
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, check=True)
        best = min(best, time.perf_counter() - t0)
        out = proc.stdout
    return best, out


def in_process_times(program: Path, repeat: int) -> tuple[float, float]:
    """Best simulation-only time of both modes: ours and the lesson's."""
    import importlib.util

    from precision_stage_ros.evaluate.simulation import simulate
    from precision_stage_ros.params.config import load_scenario
    from precision_stage_ros.params.modes import ControlMode

    spec = importlib.util.spec_from_file_location("lesson_reference", program)
    assert spec is not None and spec.loader is not None
    lesson = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(lesson)
    scenario = load_scenario()
    ours = ref = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for mode in (ControlMode.FIXED, ControlMode.ADAPTIVE):
            simulate(scenario.stage, scenario.with_mode(mode).controller)
        ours = min(ours, time.perf_counter() - t0)
        t0 = time.perf_counter()
        for adaptive in (False, True):
            lesson.simulate(adaptive=adaptive)
        ref = min(ref, time.perf_counter() - t0)
    return ours, ref


def table(stdout: str) -> list[str]:
    return [line for line in stdout.splitlines() if "RMS error" in line]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--lesson", type=Path, default=LESSON)
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        if not args.lesson.exists():
            ours, _ = best_time(
                [sys.executable, "-m", "precision_stage_ros.app.cli", "simulate", "--mode", "both"],
                Path(tmp),
                args.repeat,
            )
            print(f"precision-stage simulate --mode both: {ours:.3f} s (best of {args.repeat})")
            print(f"lesson not found at {args.lesson}; no speed-up computed")
            return 0
        program = extract_reference_program(args.lesson, Path(tmp))
        # Interleaved, so that a machine whose speed drifts treats all alike. The lesson's
        # program draws and saves a figure when matplotlib imports; timed as someone
        # timing the simulation would, matplotlib is blocked (it then prints a note and
        # skips the figure), and both figures are printed.
        blocked = [
            sys.executable,
            "-c",
            "import runpy, sys; sys.modules['matplotlib'] = None; "
            "runpy.run_path(sys.argv[1], run_name='__main__')",
            str(program),
        ]
        ours = ref = ref_blocked = float("inf")
        ours_out = ref_out = ""
        for _ in range(args.repeat):
            t, ours_out = best_time(
                [sys.executable, "-m", "precision_stage_ros", "simulate", "--mode", "both"],
                Path(tmp),
                1,
            )
            ours = min(ours, t)
            t, ref_out = best_time([sys.executable, str(program)], Path(tmp), 1)
            ref = min(ref, t)
            t, _ = best_time(blocked, Path(tmp), 1)
            ref_blocked = min(ref_blocked, t)
        print(f"precision-stage simulate --mode both:      {ours:.3f} s (best of {args.repeat})")
        print(f"lesson's Python program, plotting:         {ref:.3f} s (best of {args.repeat})")
        print(f"lesson's Python program, matplotlib blocked: {ref_blocked:.3f} s")
        same = table(ours_out) == table(ref_out)
        print(f"identical table: {'yes' if same else 'NO'}")
        print(
            f"speed-up, whole process (start-up and imports included): {ref_blocked / ours:.1f}x "
            f"against the lesson without plotting, {ref / ours:.1f}x with it"
        )
        sim_ours, sim_ref = in_process_times(program, args.repeat)
        print(
            f"simulation only, both modes: ours {sim_ours:.3f} s, lesson {sim_ref:.3f} s, "
            f"speed-up {sim_ref / sim_ours:.1f}x"
        )
        return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())

"""How long frequency-response measurement takes here (figures printed, not asserted).

Times `frf` on a 20 s excited log (200 000 samples at 10 kHz; issue 9 asks for < 2 s)
split into reading the log, estimating and the margins, and `verify` on the shipped
example (four 15 s runs; < 30 s asked).

    .venv/bin/python benchmarks/bench_frf.py
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from precision_stage_ros.analysis.frf import measure_frf
from precision_stage_ros.analysis.logs import open_run
from precision_stage_ros.analysis.verify import verify
from precision_stage_ros.evaluate.simulation import simulate
from precision_stage_ros.io.offline_log import write_simulation_log
from precision_stage_ros.params.config import load_scenario
from precision_stage_ros.params.modes import ControlMode

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "config" / "flexible_stage.yaml"


def main() -> None:
    scenario = load_scenario(EXAMPLE, overrides={"stage": {"duration_s": 21.0}}).with_mode(
        ControlMode.FIXED
    )
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "excited.mcap"
        trace = simulate(scenario.stage, scenario.controller, record_estimates=True)
        write_simulation_log(log, scenario, trace)
        started = time.perf_counter()
        import control  # noqa: F401  (its import is part of frf's time)

        imported = time.perf_counter()
        reads, totals, processes = [], [], []
        for _ in range(3):  # best of 3 each: this machine's speed drifts
            t0 = time.perf_counter()
            open_run(log)
            reads.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            measure_frf(log)
            totals.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            subprocess.run(
                [sys.executable, "-m", "precision_stage_ros", "frf", str(log), "--json"],
                check=True,
                capture_output=True,
            )
            processes.append(time.perf_counter() - t0)
    print(
        f"frf of a {scenario.stage.samples}-sample log, in process: {min(totals):.2f} s "
        f"(of it reading the log {min(reads):.2f} s); importing python-control "
        f"{imported - started:.2f} s; `precision-stage frf --json` as a process (start-up "
        f"and imports included): {min(processes):.2f} s"
    )
    started = time.perf_counter()
    verify(load_scenario(EXAMPLE))
    print(f"verify on {EXAMPLE.name}: {time.perf_counter() - started:.2f} s")


if __name__ == "__main__":
    main()

"""How closely `precision-stage play` keeps its rate: wall time of a 1 s log at
--rate 1, 2 and 4 (and as fast as possible), against the ideal, on this machine.

Figures only (a test does not assert timings). DDS stays on loopback.

    .venv/bin/python benchmarks/bench_play.py [--duration 1.0]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=1.0, help="log length (s)")
    args = parser.parse_args()
    from precision_stage_ros.evaluate.simulation import simulate
    from precision_stage_ros.io.offline_log import write_simulation_log
    from precision_stage_ros.params.config import load_scenario
    from precision_stage_ros.params.modes import ControlMode

    scenario = load_scenario(overrides={"stage": {"duration_s": args.duration}})
    scenario = scenario.with_mode(ControlMode.ADAPTIVE)
    trace = simulate(scenario.stage, scenario.controller, record_estimates=True)
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    env.setdefault("ROS_DOMAIN_ID", str(200 + os.getpid() % 30))
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "bench.mcap"
        write_simulation_log(log, scenario, trace)
        print(f"log: {args.duration:g} s, {6 * scenario.stage.samples + 1} messages")
        for rate in ("1", "2", "4", None):
            flags = ["--rate", rate] if rate else ["--as-fast-as-possible"]
            t0 = time.perf_counter()
            done = subprocess.run(
                [sys.executable, "-m", "precision_stage_ros", "play", str(log), *flags],
                env=env,
                capture_output=True,
                text=True,
            )
            wall = time.perf_counter() - t0
            if done.returncode != 0:
                print(done.stderr, file=sys.stderr)
                return done.returncode
            played_s = float(done.stdout.split(" messages in ")[1].split(" s ")[0])
            if rate:
                ideal_s = args.duration / float(rate)
                pace = (
                    f"playing took {played_s:.3f} s against {ideal_s:.3f} s at {rate}x "
                    f"({100 * (played_s / ideal_s - 1):+.1f} %)"
                )
            else:
                pace = f"playing took {played_s:.3f} s"
            print(f"{' '.join(flags):22s} {pace}; whole process {wall:.3f} s")
            print(f"{'':22s} {done.stdout.strip()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Run the test suite while another load keeps both cores busy (issue 11, point 6).

The suite must pass on a busy machine: this starts one CPU hog per core (plain
busy loops at normal priority, each ending by itself after --hog-seconds, and
stopped by PID when the suite ends), runs pytest as `make test` does, and
prints the suite's result and wall time.

    .venv/bin/python benchmarks/busy_suite.py [--hog-seconds 1800] [pytest args...]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

HOG = """
import time
deadline = time.monotonic() + {seconds}
while time.monotonic() < deadline:
    sum(i * i for i in range(10_000))
"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--hog-seconds",
        type=float,
        default=1800.0,
        help="each hog ends by itself after this long (default 1800 s)",
    )
    parser.add_argument("--hogs", type=int, default=os.cpu_count() or 2)
    args, pytest_args = parser.parse_known_args()
    hogs = [
        subprocess.Popen([sys.executable, "-c", HOG.format(seconds=args.hog_seconds)])
        for _ in range(args.hogs)
    ]
    started = time.monotonic()
    try:
        env = {
            **os.environ,
            "PRECISION_STAGE_REQUIRE_ROS": "1",
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        }
        code = subprocess.call([sys.executable, "-m", "pytest", *pytest_args], env=env)
    finally:
        for hog in hogs:  # ours, by PID
            hog.kill()
            hog.wait()
    wall = time.monotonic() - started
    print(
        f"busy_suite: pytest exit {code} after {wall:.0f} s with {len(hogs)} busy-loop "
        f"hogs on {os.cpu_count()} cores"
    )
    return code


if __name__ == "__main__":
    sys.exit(main())

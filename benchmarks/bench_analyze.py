"""Time `precision-stage analyze` on a 2 s log, beside rosbags reading the same file.

    .venv/bin/python benchmarks/bench_analyze.py [LOG.mcap]

Without a LOG, the bundled benchmark (adaptive) is written offline first.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path


def best(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        if len(sys.argv) > 1:
            log = Path(sys.argv[1])
        else:
            log = Path(tmp) / "adaptive.mcap"
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "precision_stage_ros.app.cli",
                    "simulate",
                    "--mode",
                    "adaptive",
                    "--mcap",
                    str(log),
                ],
                check=True,
                capture_output=True,
            )
        whole = best(
            lambda: subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "precision_stage_ros.app.cli",
                    "analyze",
                    str(log),
                    "--json",
                ],
                check=True,
                capture_output=True,
            )
        )
        print(f"precision-stage analyze (whole process): {whole:.3f} s")

        from precision_stage_ros.analysis.report import analyze

        print(f"analyze, in process:                     {best(lambda: analyze(log)):.3f} s")

        from rosbags.highlevel import AnyReader

        def rosbags_read() -> None:
            with AnyReader([log]) as reader:
                for connection, _t, raw in reader.messages():
                    reader.deserialize(raw, connection.msgtype)

        print(f"rosbags AnyReader, read + deserialize:   {best(rosbags_read, 1):.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""A large Monte Carlo of the benchmark with its acceptance file (issue 29): wall time,
the peak memory of the whole process tree, the share failing with its interval, and
the Parquet table read back by pyarrow.

The manufacturing spread: mass normal(0.65, 0.03) kg, damping normal(18, 1) N·s/m,
Coulomb friction uniform(0.45, 0.65) N, the ripple's sine uniform(0.25, 0.40) N; both
modes, so 2 × --samples runs. ``--cluster``: on a Dask ``LocalCluster`` of 2 workers
(one thread each) on loopback, started here, instead of 2 local worker processes.

Memory is the sum of the tree's proportional set sizes (PSS, /proc/PID/smaps_rollup:
the pages forked workers share with their parent counted once, not per process),
sampled every 0.2 s: the sweep, its workers, and with --cluster the scheduler and its
workers.

    .venv/bin/python benchmarks/bench_monte_carlo.py [--samples 100000] [--cluster]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SPREAD = [
    "stage.mass_kg=normal(0.65,0.03)",
    "stage.damping_n_s_per_m=normal(18,1)",
    "stage.coulomb_friction_n=uniform(0.45,0.65)",
    "stage.ripple_sin_n[0]=uniform(0.25,0.40)",
]


def _children() -> dict[int, list[int]]:
    tree: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            tree.setdefault(int(fields[1]), []).append(int(entry.name))
    return tree


def tree_pss_bytes(root: int) -> int:
    """The PSS of ``root`` and every descendant, now."""
    tree, total, todo = _children(), 0, [root]
    while todo:
        pid = todo.pop()
        todo += tree.get(pid, [])
        try:
            for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
                if line.startswith("Pss:"):
                    total += int(line.split()[1]) * 1024
                    break
        except OSError:
            continue
    return total


class PeakMemory(threading.Thread):
    def __init__(self, root: int):
        super().__init__(daemon=True)
        self.root, self.peak, self.done = root, 0, threading.Event()

    def run(self) -> None:
        while not self.done.wait(0.2):
            self.peak = max(self.peak, tree_pss_bytes(self.root))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=100_000)
    parser.add_argument("--cluster", action="store_true")
    args = parser.parse_args()
    cluster = None
    where = ["--workers", "2"]
    if args.cluster:
        from distributed import LocalCluster

        cluster = LocalCluster(
            n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
        )
        where = ["--scheduler", cluster.scheduler_address]
    monitor = PeakMemory(os.getpid())  # this process: the cluster's are its children
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "mc"
        command = [
            sys.executable,
            "-m",
            "precision_stage_ros",
            "sweep",
            *(arg for item in SPREAD for arg in ("--distribution", item)),
            "--samples",
            str(args.samples),
            "--spec",
            str(REPO / "config" / "acceptance.yaml"),
            *where,
            "--no-plot",
            "--json",
            "--out",
            str(out),
        ]
        monitor.start()
        started = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True)
        wall = time.perf_counter() - started
        monitor.done.set()
        monitor.join()
        if cluster is not None:
            cluster.close()
        if done.returncode != 0:
            print(done.stderr, file=sys.stderr)
            return done.returncode
        summary = json.loads(done.stdout)
        import pyarrow.parquet as pq

        parquet = pq.ParquetFile(out / "scenarios.parquet")
        rows, groups = parquet.metadata.num_rows, parquet.metadata.num_row_groups
        passed = sum(
            int(b.column("passed").to_numpy(zero_copy_only=False).sum())
            for b in parquet.iter_batches(columns=["passed"])
        )
    runs = summary["finished"]
    print(
        f"Monte Carlo, {args.samples} scenarios x 2 modes on "
        f"{'a Dask LocalCluster (2 workers, loopback)' if cluster else '2 local workers'}: "
        f"{runs} runs in {wall:.0f} s ({runs / wall:.0f} runs/s), peak memory (PSS, the "
        f"whole tree) {monitor.peak / 2**20:.0f} MB"
    )
    for mode, entry in summary["modes"].items():
        failing = entry["failing"]
        low, high = failing["ci95"]
        print(
            f"  {mode:>8s}: failing the spec {failing['count']}/{failing['runs']} = "
            f"{100 * failing['share']:.3f} % (95 % CI {100 * low:.3f}-{100 * high:.3f} %)"
        )
    print(f"  scenarios.parquet: {rows} rows in {groups} row groups (pyarrow), {passed} passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())

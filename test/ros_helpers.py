"""Helpers for the tests that start DDS participants."""

from __future__ import annotations

import os
from pathlib import Path

SHM = Path("/dev/shm")


def fastdds_shm_files() -> set[str]:
    """Fast DDS shared-memory files (segments, locks, semaphores) now present."""
    if not SHM.is_dir():
        return set()
    return {p.name for p in SHM.iterdir()
            if p.name.startswith(("fastrtps_", "sem.fastrtps_", "fast_datasharing", "fastdds_",
                                  "sem.fastdds_"))}


def children_of(pid: int) -> list[int]:
    """PIDs whose parent is ``pid`` (from /proc; no process-name matching)."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        # Field 4 (after the parenthesised command) is the parent PID.
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid:
            out.append(int(entry.name))
    return out


def my_children() -> list[int]:
    return children_of(os.getpid())

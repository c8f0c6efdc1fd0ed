"""The way out of a process stuck holding the GIL (ros/hard_exit.py): C timers remove
the files and end the process with the code given, while no Python can run."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

STUCK = textwrap.dedent(
    """
    import ctypes, os, sys, threading
    from precision_stage_ros.ros.hard_exit import HardExit
    # A Python timer beside it must never run: the GIL is held.
    python_timer = threading.Timer(0.2, lambda: os._exit(99))
    python_timer.start()
    hard = HardExit()
    if not hard.arm(unlink_at_s=0.3, unlink=sys.argv[1:], exit_at_s=0.6, code=7):
        sys.exit(98)
    if os.environ.get("CANCEL") == "1":
        hard.cancel()
        python_timer.cancel()
        ctypes.PyDLL(None).usleep(1_000_000)  # past both timers' times
        sys.exit(0)
    # As a stuck participant deletion does: C code that keeps the GIL, for 30 s.
    ctypes.PyDLL(None).usleep(30_000_000)
    sys.exit(97)
    """
)


def _run(tmp_path, *, cancel: bool) -> tuple[int, list[bool]]:
    files = [tmp_path / "segment", tmp_path / "port_el"]
    for path in files:
        path.write_bytes(b"\\0")
    env = {"CANCEL": "1" if cancel else "0", "PATH": "/usr/bin:/bin"}
    done = subprocess.run(
        [sys.executable, "-c", STUCK, *map(str, files)], env=env, timeout=25, check=False
    )
    return done.returncode, [path.exists() for path in files]


def test_the_files_go_and_the_process_ends_with_its_code_while_the_gil_is_held(tmp_path):
    code, exist = _run(tmp_path, cancel=False)
    if code == 98:
        pytest.skip("no SIGEV_THREAD timers on this platform")
    assert code == 7 and exist == [False, False]


def test_cancelled_they_do_nothing(tmp_path):
    code, exist = _run(tmp_path, cancel=True)
    if code == 98:
        pytest.skip("no SIGEV_THREAD timers on this platform")
    assert code == 0 and exist == [True, True]

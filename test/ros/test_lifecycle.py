"""A node process's life (ros/lifecycle.py, ros/signals.py): its own handling of
SIGINT/SIGTERM (``signals.StopSignals``), its threads' placement, and a shutdown that hangs.

Each case runs in a fresh interpreter: the handlers are process-wide and must not
touch the test process. rclpy's default handler shut the context down from its
signal thread while the main thread destroyed a publisher (SIGSEGV on CI); these
check what replaced it: a signal wakes every wait, whatever thread the kernel gives
it to, and the context stays valid until the node shuts it down itself.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from .conftest import Nodes

pytestmark = pytest.mark.ros  # starts ROS 2 processes

PROBE = textwrap.dedent(
    """
    import json, signal, threading, time
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import try_shutdown
    from precision_stage_ros.ros.signals import STOP
    from precision_stage_ros.ros.waitset import SampleWaitSet

    STOP.install()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("stop_probe")
    publisher = node.create_publisher(__import__("std_msgs.msg").msg.UInt64, "probe", 1)
    waiter = SampleWaitSet(node, [])
    # Not the main thread: the kernel may give a process's signal to any thread.
    other = threading.Thread(target=time.sleep, args=(120,), daemon=True)
    other.start()

    def send():
        time.sleep(0.5)
        signal.pthread_kill(other.ident, signal.SIGINT)

    threading.Thread(target=send, daemon=True).start()
    waiter.wait(-1)  # no timeout: only the stop guard can end it
    state = {{"interrupted": waiter.interrupted, "requested": STOP.requested.is_set(),
             "context_ok": node.context.ok()}}
    waiter.destroy()
    node.destroy_publisher(publisher)
    node.destroy_node()
    try_shutdown()
    print(json.dumps(state), flush=True)
    for _ in range({more_signals}):
        signal.pthread_kill(other.ident, signal.SIGINT)
        time.sleep(0.3)  # one at a time: a signal sent while one is pending merges with it
    while {more_signals}:  # a node stuck where it never waits again
        time.sleep(0.05)
    """
)


def run_probe(nodes: Nodes, more_signals: int) -> subprocess.CompletedProcess[str]:
    """The probe; ``more_signals`` SIGINTs after its clean stop."""
    return subprocess.run(
        [sys.executable, "-c", PROBE.format(more_signals=more_signals)],
        env=nodes.env,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_a_signal_to_any_thread_ends_an_endless_wait_with_the_context_still_valid(nodes):
    done = run_probe(nodes, more_signals=0)
    assert done.returncode == 0, done.stderr
    state = json.loads(done.stdout.splitlines()[0])
    # Woken although the signal went to another thread and the wait had no timeout;
    # the context was not shut down under the main thread (rclpy's handler would have).
    assert state == {"interrupted": True, "requested": True, "context_ok": True}, done.stderr
    assert "Traceback" not in done.stderr and "Fatal Python error" not in done.stderr


def test_the_third_signal_ends_a_node_that_never_waits(nodes):
    done = run_probe(nodes, more_signals=2)
    # The probe loops forever after its clean stop: only the third SIGINT ends it,
    # with the status a shell gives a process ended by SIGINT.
    assert done.returncode == 128 + 2, (done.returncode, done.stderr)


def allowed_cpus_of_every_thread(pid: int) -> dict[str, str]:
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        status = (task / "status").read_text()
        comm = (task / "comm").read_text().strip()
        line = next(x for x in status.splitlines() if x.startswith("Cpus_allowed_list:"))
        out[f"{comm}/{task.name}"] = line.split(":", 1)[1].strip()
    return out


def test_cpu_affinity_places_every_thread_of_the_node(nodes):
    """The node's own threads and Fast DDS's, on the one CPU asked for (here the last
    CPU this test may use, so that it differs from the default where it can)."""
    cpu = max(os.sched_getaffinity(0))
    proc = nodes.start("controller", "controller", {"cpu_affinity": [cpu]}, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    placed: dict[str, str] = {}
    # The controller waits for a stage; once it has placed its threads it stays so.
    while time.monotonic() < deadline and proc.poll() is None:
        placed = allowed_cpus_of_every_thread(proc.pid)
        if any(name.startswith("dds.") for name in placed) and set(placed.values()) == {str(cpu)}:
            break
        time.sleep(0.2)
    assert any(name.startswith("dds.") for name in placed), placed
    assert set(placed.values()) == {str(cpu)}, placed
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=30) == 0


@pytest.mark.parametrize(
    ("cpus", "needle"),
    [([4096], "CPU 4096 is not available to this process"), ([-1, 0], "-1 (as started)")],
)
def test_a_cpu_affinity_that_cannot_be_is_one_error_line(nodes, cpus, needle):
    proc = nodes.start("stage", "stage", {"cpu_affinity": cpus}, stderr=subprocess.PIPE)
    assert proc.wait(timeout=60) == 2
    err = proc.stderr.read().decode()
    errors = [line for line in err.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and needle in errors[0], err


STUCK = textwrap.dedent(
    """
    import time
    from rclpy.node import Node
    from precision_stage_ros.ros import lifecycle

    class App:
        def __init__(self, allow):
            self.node = Node("stuck_probe")
            # The Fast DDS deadlock, stood in for: the node's destruction never returns.
            self.node.destroy_node = lambda: time.sleep(600)

        def close(self):
            pass

    raise SystemExit(lifecycle.run_node([], "probe", App, lambda app: None))
    """
)


def test_a_node_whose_destruction_hangs_leaves_with_its_exit_code(nodes):
    done = subprocess.run(
        [sys.executable, "-c", STUCK],
        env={**nodes.env, "PRECISION_STAGE_SHUTDOWN_GRACE_S": "2"},
        capture_output=True,
        text=True,
        timeout=60,
    )
    # The run itself succeeded: 0, after the grace (not the 600 s the destruction
    # would take: the timeout above), with the reason on stderr.
    assert done.returncode == 0, done.stderr
    assert "did not finish destroying this node within 2 s" in done.stderr
    # It removed the shared-memory files only it held: the teardown finds none left.


# The deadlock as it was seen: inside destroy_node, in C, holding the GIL (PyDLL calls
# do not release it), so no Python thread, the grace timer's included, can run.
STUCK_WITH_THE_GIL = STUCK.replace(
    "self.node.destroy_node = lambda: time.sleep(600)",
    "import ctypes; self.node.destroy_node = lambda: ctypes.PyDLL(None).sleep(600)",
)


def test_a_destruction_that_hangs_holding_the_gil_still_ends(nodes):
    done = subprocess.run(
        [sys.executable, "-c", STUCK_WITH_THE_GIL],
        env={**nodes.env, "PRECISION_STAGE_SHUTDOWN_GRACE_S": "2"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    # No Python runs, so C timers (ros/hard_exit.py) do the grace timer's work: after
    # faulthandler's C thread has printed every thread's stack (0.5 s past the grace),
    # they remove the files only this node held and leave with the code its run earned
    # (0, as the test above), 1.5 s past the grace: the teardown finds no file left.
    assert done.returncode == 0, done.stderr
    assert "Timeout (0:00:02.500000)!" in done.stderr and "in shutdown" in done.stderr


def held_then(*lines: str) -> subprocess.CompletedProcess:
    """A Python process that holds the stop signals (as a node module's first line
    does), then runs ``lines``."""
    script = "\n".join(
        (
            "import os, signal, time",
            "from precision_stage_ros.ros import early_stop",
            "early_stop.hold()",
            *lines,
        )
    )
    return subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60
    )


def test_a_stop_signal_held_during_the_imports_is_a_stop_request():
    # As a node process starts: early_stop.hold() before the heavy imports, a SIGINT
    # meanwhile (written down, not raised), then StopSignals.install(): the request
    # is there, as if the signal had come after.
    done = held_then(
        "os.kill(os.getpid(), signal.SIGINT)",
        "assert early_stop.held() == [signal.SIGINT]",
        "from precision_stage_ros.ros.signals import STOP",
        "STOP.install()",
        "print(STOP.requested.wait(10))",
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["True"]


def test_a_third_stop_signal_while_held_ends_the_process():
    # Held, a signal is written down; a node stuck in its imports must still be
    # stoppable from the keyboard, as StopSignals makes it once installed.
    done = held_then(
        "for _ in range(early_stop.FORCE_AFTER):",
        "    os.kill(os.getpid(), signal.SIGINT)",
        "time.sleep(30)",
        "print('still here')",
    )
    assert done.returncode == 128 + signal.SIGINT, (done.returncode, done.stderr[-2000:])
    assert "still here" not in done.stdout

"""The nodes' own handling of SIGINT/SIGTERM (``ros.common.StopSignals``).

Each case runs in a fresh interpreter: the handlers are process-wide and must not
touch the test process. rclpy's default handler shut the context down from its
signal thread while the main thread destroyed a publisher (SIGSEGV on CI); these
check what replaced it: a signal wakes every wait, whatever thread the kernel gives
it to, and the context stays valid until the node shuts it down itself.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("rclpy")

from ..ros_helpers import Nodes

pytestmark = pytest.mark.ros  # starts ROS 2 processes

PROBE = textwrap.dedent(
    """
    import json, signal, threading, time
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import try_shutdown
    from precision_stage_ros.ros.common import STOP, SampleWaitSet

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


@pytest.fixture
def nodes():
    n = Nodes()
    yield n
    n.cleanup()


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

"""A stop signal is never lost while StopSignals takes over from early_stop's handler
(ros/signals.py): a SIGINT raised at every step of ``install`` becomes a stop request.
Each case in a process of its own (the signal handlers are the process's)."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytest.importorskip("rclpy")
pytestmark = pytest.mark.rclpy  # run again on Kilted (make test-kilted)

# Every call install makes to the signal module is wrapped so that a SIGINT can be
# raised just before or just after it: point N is the N-th of those instants.
PROBE = r"""
import signal, sys
from precision_stage_ros.ros import early_stop, signals

early_stop.hold()
point, seen = int(sys.argv[1]), [0]
real_signal, real_wakeup = signal.signal, signal.set_wakeup_fd

def instant():
    seen[0] += 1
    if seen[0] == point:
        signal.raise_signal(signal.SIGINT)

def wrapped(real):
    def call(*args, **kwargs):
        instant()
        out = real(*args, **kwargs)
        instant()
        return out
    return call

signal.signal, signal.set_wakeup_fd = wrapped(real_signal), wrapped(real_wakeup)
stop = signals.StopSignals()
stop.install()
signal.signal, signal.set_wakeup_fd = real_signal, real_wakeup
print(seen[0], stop.requested.wait(5.0))
"""
# install's calls: set_wakeup_fd and one signal.signal per stop signal, each with an
# instant before and after.
INSTANTS = 2 * (1 + 2)


@pytest.mark.parametrize("point", range(1, INSTANTS + 1))
def test_a_sigint_at_any_step_of_the_handover_is_a_stop_request(point):
    done = subprocess.run(
        [sys.executable, "-c", PROBE, str(point)], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    instants, requested = done.stdout.split()
    assert int(instants) == INSTANTS  # the probe raised where it says
    assert requested == "True", f"the SIGINT at instant {point} was lost"

"""The controller's watchdog names what it saw (ros/controller_loop.watchdog_reason):
its own stall, the encoder's silence, or both when it cannot tell them apart. One
process, no nodes: the truth table the loop's latch reads."""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")
from precision_stage_ros.ros.controller_loop import watchdog_reason

pytestmark = pytest.mark.rclpy  # run again on Kilted (make test-kilted)

OWN = "the controller itself did not run"
SILENT = "no encoder sample for"


def test_a_sample_queued_after_a_gap_of_our_own_is_our_stall_alone():
    reason = watchdog_reason(silent_s=1.6, own_gap_s=1.5, queued=True, timeout_s=1.0)
    assert reason.startswith(OWN) and "1.5 s" in reason and SILENT not in reason


def test_an_encoder_silent_while_we_ran_is_the_encoders_silence():
    reason = watchdog_reason(silent_s=1.25, own_gap_s=0.1, queued=False, timeout_s=1.0)
    assert reason == f"{SILENT} 1.25 s"


def test_nothing_queued_after_our_own_gap_says_both():
    """The stage stopped while the machine starved the controller (seen beside
    busy_suite): the silence is reported, and how much of it was ours."""
    reason = watchdog_reason(silent_s=1.52, own_gap_s=1.11, queued=False, timeout_s=1.0)
    assert reason.startswith(f"{SILENT} 1.52 s") and "1.11 s of it" in reason and OWN in reason


def test_a_gap_of_our_own_at_the_timeout_is_not_past_it():
    reason = watchdog_reason(silent_s=1.2, own_gap_s=1.0, queued=False, timeout_s=1.0)
    assert reason == f"{SILENT} 1.2 s"

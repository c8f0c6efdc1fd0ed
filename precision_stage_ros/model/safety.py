"""Measurement safety around the controller: nothing implausible reaches the actuator.

Each encoder sample is checked before the control law sees it. A non-finite
position, a jump larger than ``max_position_jump_m``, or a sample that is not
newer than the last one (duplicate, stale or out of order) is rejected: the
safe force (``safe_force_n``, 0 N by default) is held, the fault is counted and
flagged, and θ̂ does not move. ``fault_latch_count`` consecutive faults, a
non-finite force from the law, or the encoder watchdog latch the fault state:
safe force until :meth:`SupervisedController.reset_fault`.

ROS-free; time is the sample index.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple

from ..params.values import ControllerParams
from .codegen import Block
from .controller import AdaptiveController, ControlOutput, make_tuple


def jump_check(qm: float, previous_qm: float, *, max_jump: float) -> bool:
    plausible = abs(qm - previous_qm) <= max_jump
    return plausible


JUMP_CHECK = Block(
    "jump check",
    "|q_k − q_prev| ≤ Δq_max (q_prev: the last accepted sample's; a NaN is not plausible)",
    jump_check,
)
"""The supervisor's test of a finite sample against the last accepted one: the
objects call it (:meth:`SupervisedController.step`), the offline loop and the batch
kernel have it written out (a sample that fails it leaves their fast path)."""


class Fault(IntEnum):
    """Why a sample was not run (0: it was)."""

    NONE = 0
    NON_FINITE_POSITION = 1
    POSITION_JUMP = 2
    DUPLICATE_SAMPLE = 3
    OUT_OF_ORDER_SAMPLE = 4
    NON_FINITE_FORCE = 5
    LATCHED = 6
    """The sample itself was fine, but a latched fault holds the safe force."""
    ENCODER_TIMEOUT = 7
    UNREADABLE_SAMPLE = 8
    """A message on the encoder topic that does not decode: it has no answer."""


# The members the loop compares with every sample, bound once: an enum member looked
# up on its class costs 0.24 µs, a module constant 0.06 µs.
_ACCEPTED = Fault.NONE
_POSITION_JUMP = Fault.POSITION_JUMP


class SupervisedOutput(NamedTuple):
    output: ControlOutput
    fault: Fault
    fault_count: int
    latched: bool


class SupervisedController:
    __slots__ = (
        "controller",
        "fault_count",
        "consecutive_faults",
        "latched",
        "latch_reason",
        "_last_k",
        "_last_position",
        "_ramp_from_k",
        "_ramp_pending",
    )

    def __init__(self, params: ControllerParams):
        self.controller = AdaptiveController(params)
        self.fault_count = 0
        self.consecutive_faults = 0
        self.latched = False
        self.latch_reason = Fault.NONE
        self._last_k: int | None = None
        self._last_position: float | None = None
        # Bumpless start: ramp in when the first sample is not sample 0
        # (a restart mid-run) and after a fault reset.
        self._ramp_from_k: int | None = None
        self._ramp_pending = True

    @property
    def params(self) -> ControllerParams:
        return self.controller.params

    def configure(self, params: ControllerParams) -> None:
        self.controller.configure(params)

    def reset_fault(self) -> bool:
        """Clear a latched fault; True if one was latched (otherwise nothing changes)."""
        was = self.latched
        if not was:
            return False
        self.latched = False
        self.latch_reason = Fault.NONE
        self.consecutive_faults = 0
        self._last_position = None  # the stage may have moved while we held
        self.controller.hold(self.controller.last_force_n)
        self._ramp_pending = True
        return True

    def reject_unreadable(self) -> None:
        """A message that is not a sample at all: counted like any other fault."""
        self.fault_count += 1
        self.consecutive_faults += 1
        if self.consecutive_faults >= self.params.fault_latch_count:
            self._latch(Fault.UNREADABLE_SAMPLE)

    def watchdog_expired(self) -> None:
        """Encoder samples stopped arriving."""
        self.fault_count += 1
        self._latch(Fault.ENCODER_TIMEOUT)

    def _latch(self, reason: Fault) -> None:
        if not self.latched:
            self.latched = True
            self.latch_reason = reason

    def _check(self, k: int, q: float) -> Fault:
        if not math.isfinite(q):
            return Fault.NON_FINITE_POSITION
        if self._last_k is not None:
            if k == self._last_k:
                return Fault.DUPLICATE_SAMPLE
            if k < self._last_k:
                return Fault.OUT_OF_ORDER_SAMPLE
        if self._last_position is not None and not jump_check(
            q, self._last_position, max_jump=self.controller.params.max_position_jump_m
        ):
            return _POSITION_JUMP
        return _ACCEPTED

    def _safe(self, fault: Fault) -> SupervisedOutput:
        p = self.params
        force = p.safe_force_n
        self.controller.hold(force)
        nan = math.nan
        out = ControlOutput(force, force, nan, nan, nan, nan, False, False)
        return SupervisedOutput(out, fault, self.fault_count, self.latched)

    def step(self, k: int, measured_position_m: float) -> SupervisedOutput:
        fault = self._check(k, measured_position_m)
        if fault is not _ACCEPTED:
            self.fault_count += 1
            self.consecutive_faults += 1
            if self.consecutive_faults >= self.params.fault_latch_count:
                self._latch(fault)
            return self._safe(fault)
        # An accepted sample moves the order and jump references on.
        self._last_k = k
        self._last_position = measured_position_m
        self.consecutive_faults = 0
        if self.latched:
            return self._safe(Fault.LATCHED)
        if self._ramp_pending:
            self._ramp_pending = False
            self._ramp_from_k = k if (k > 0 or self.fault_count) else None
        scale = 1.0
        if self._ramp_from_k is not None:
            ramp_samples = self.params.resume_ramp_s * self.params.sample_rate_hz
            done = (k - self._ramp_from_k + 1) / ramp_samples if ramp_samples > 0 else 1.0
            if done >= 1.0:
                self._ramp_from_k = None
            else:
                scale = max(0.0, done)
        try:
            out = self.controller.step(k, measured_position_m, scale)
        except (ValueError, OverflowError):
            # math.sin of an overflowed phase raises instead of returning NaN: an
            # absurd (if finite) position leaves the law without a force.
            out = None
        if out is None or not math.isfinite(out.force_n):
            self.fault_count += 1
            self._latch(Fault.NON_FINITE_FORCE)
            return self._safe(Fault.NON_FINITE_FORCE)
        return make_tuple(SupervisedOutput, (out, _ACCEPTED, self.fault_count, False))

"""The shapes of the messages this package publishes, declared once (ROS-free).

Every data topic is a ``sensor_msgs/JointState`` stamped t_k; which of its
arrays each one fills, and with what, is said here and used by the stage node,
the controller node and the offline log writer alike. The controller's status
is a named vector (``name`` = :data:`STATUS_FIELDS`), built from a
:class:`StatusRecord` with named fields; so are the nodes' timing records,
:class:`StageTimingRecord` and :class:`ControllerTimingRecord`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

from .cdr import JointStateEncoder, JointStateRecord
from .topics import JOINT_NAME

Encode = Callable[..., bytes]


class StatusRecord(NamedTuple):
    """controller/status of one sample; the field order is the vector's layout."""

    sample_index: int
    error_m: float
    sliding_error_m_per_s: float
    unsaturated_force_n: float
    force_n: float
    reference_m: float
    velocity_estimate_m_per_s: float
    saturated: bool
    adaptation_active: bool
    fault: int = 0
    """A :class:`precision_stage_ros.model.safety.Fault` code (0: none)."""
    fault_count: int = 0
    fault_latched: bool = False
    last_change_sample: int = -1
    """The sample at which the last accepted parameter change took effect (-1: none)."""
    # What happened before this sample, between samples; 1 on the one sample that
    # follows it. With the applied changes on PARAMETERS_TOPIC, they let replay
    # re-run a live-tuned, reset or restarted run exactly.
    controller_started: bool = False
    estimates_reset: bool = False
    fault_reset: bool = False
    watchdog_expired: bool = False
    excitation_n: float = 0.0
    """d, the excitation in force_n (force_n = u_c + d; 0 without one)."""

    def vector(self) -> tuple[float, ...]:
        """The ``position`` array of the message, in STATUS_FIELDS order: the record
        itself, a tuple, since the encoder writes each int or bool field as the double
        ``float()`` gives (the same bytes; converting first cost 1.5 µs a sample)."""
        return self  # type: ignore[return-value]


STATUS_FIELDS: tuple[str, ...] = StatusRecord._fields


class StageTimingRecord(NamedTuple):
    """stage/timing of one sample (wall clock, perf_counter): the loop's side of it."""

    sample_index: int
    round_trip_us: float
    """From the encoder sample's publish call to its command taken: the controller's
    answer as the stage sees it (transport both ways, the controller's work)."""
    integration_us: float
    """The plant's step over the sample (the stage's own computation)."""
    release_late_us: float = math.nan
    """pacing realtime: how long after t₀ + k·dt the sample was released (NaN in
    lock-step, where there is no schedule)."""
    applied_sample: int = -1
    """The sample whose command was applied over this one (k when on time; -1: none,
    0 N in lock-step after the timeout, or the late-command policy's zero)."""

    def vector(self) -> tuple[float, ...]:
        """The ``position`` array of the message: the record itself (see StatusRecord)."""
        return self  # type: ignore[return-value]


class ControllerTimingRecord(NamedTuple):
    """controller/timing of one sample (wall clock, perf_counter)."""

    sample_index: int
    compute_us: float
    """From the encoder message taken to the command ready to write: decoding, the
    supervised law and update, encoding."""
    write_us: float
    """The command's publish call (the DDS write), apart."""

    def vector(self) -> tuple[float, ...]:
        """The ``position`` array of the message: the record itself (see StatusRecord)."""
        return self  # type: ignore[return-value]


STAGE_TIMING_FIELDS: tuple[str, ...] = StageTimingRecord._fields
CONTROLLER_TIMING_FIELDS: tuple[str, ...] = ControllerTimingRecord._fields


@dataclass(frozen=True)
class MessageShapes:
    """One encoder per data topic: ``encode(t_ns, positions, velocities, efforts)``."""

    encoder: Encode
    """stage/encoder: position = (measured q,)."""
    state: Encode
    """stage/state: position = (true q,), velocity = (true q̇,), effort = (applied u,)."""
    command: Encode
    """controller/command: effort = (u,)."""
    estimates: Encode
    """controller/estimates: position = θ̂, named by the estimates."""
    status: Encode
    """controller/status: position = StatusRecord.vector(), named by STATUS_FIELDS."""
    stage_timing: Encode
    """stage/timing: position = StageTimingRecord.vector(), named by its fields."""
    controller_timing: Encode
    """controller/timing: position = ControllerTimingRecord.vector(), likewise."""
    read_encoder: Callable[[bytes], JointStateRecord]
    """A stage/encoder message back (names not read), fastest when it has our shape."""
    read_command: Callable[[bytes], JointStateRecord]
    """A controller/command message back (names not read), likewise."""


class MessageEncoders(NamedTuple):
    """The data topics' encoders themselves (``encode`` and ``encode_many``), of which
    :class:`MessageShapes` holds the per-message calls."""

    encoder: JointStateEncoder
    state: JointStateEncoder
    command: JointStateEncoder
    estimates: JointStateEncoder
    status: JointStateEncoder
    stage_timing: JointStateEncoder
    controller_timing: JointStateEncoder


def message_encoders(estimate_names: Sequence[str]) -> MessageEncoders:
    joint = [JOINT_NAME]
    return MessageEncoders(
        encoder=JointStateEncoder(name=joint, positions=1),
        state=JointStateEncoder(name=joint, positions=1, velocities=1, efforts=1),
        command=JointStateEncoder(name=joint, positions=0, efforts=1),
        estimates=JointStateEncoder(name=tuple(estimate_names), positions=len(estimate_names)),
        status=JointStateEncoder(name=STATUS_FIELDS, positions=len(STATUS_FIELDS)),
        stage_timing=JointStateEncoder(
            name=STAGE_TIMING_FIELDS, positions=len(STAGE_TIMING_FIELDS)
        ),
        controller_timing=JointStateEncoder(
            name=CONTROLLER_TIMING_FIELDS, positions=len(CONTROLLER_TIMING_FIELDS)
        ),
    )


def message_shapes(estimate_names: Sequence[str]) -> MessageShapes:
    e = message_encoders(estimate_names)
    return MessageShapes(
        encoder=e.encoder.encode,
        state=e.state.encode,
        command=e.command.encode,
        estimates=e.estimates.encode,
        status=e.status.encode,
        stage_timing=e.stage_timing.encode,
        controller_timing=e.controller_timing.encode,
        read_encoder=e.encoder.read,
        read_command=e.command.read,
    )

"""Batched telemetry: many samples' logger-only messages in one message (ROS-free).

With ``telemetry_batch_samples`` = N > 1 (stage and controller; default 1, the
per-sample contract), a node publishes the messages that only the logger reads
(/clock, stage/state and stage/timing; controller/estimates, controller/status and
controller/timing) not one
by one but N samples at a time, on ``stage/telemetry`` and ``controller/telemetry``.
Each entry of a batch is the exact serialized message the per-sample contract would
have published; the logger writes every entry to its own topic, stamped as it
would have been, so the log is the same either way (and analyze, replay and play
read it alike). Only stage/encoder and controller/command, the loop itself, stay
per sample on the live graph.

On the wire a batch is a ``std_msgs/msg/UInt8MultiArray`` (no layout
dimensions) whose ``data`` is a :data:`BATCH_MAGIC` record:

    magic    4 bytes  b"PSTB"
    version  uint8    BATCH_VERSION
    entries  repeated until the end of data:
        topic    uint8    index into BATCH_TOPICS
        length   uint32   (little-endian) bytes of the message that follows
        message  bytes    the serialized message (CDR, with its own header)
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import NamedTuple

from ..errors import LogError
from .cdr import CDR_LE_HEADER
from .topics import (
    CLOCK_TOPIC,
    CONTROLLER_TIMING_TOPIC,
    ESTIMATES_TOPIC,
    STAGE_TIMING_TOPIC,
    STATE_TOPIC,
    STATUS_TOPIC,
)

BATCH_MAGIC = b"PSTB"
BATCH_VERSION = 1
# An entry's topic byte is its index here: never reorder, only append.
BATCH_TOPICS: tuple[str, ...] = (
    CLOCK_TOPIC,
    STATE_TOPIC,
    ESTIMATES_TOPIC,
    STATUS_TOPIC,
    STAGE_TIMING_TOPIC,
    CONTROLLER_TIMING_TOPIC,
)
TOPIC_INDEX = {topic: index for index, topic in enumerate(BATCH_TOPICS)}

_ENTRY = struct.Struct("<BI")
"""An entry's head: topic index, message length."""
_MULTIARRAY = struct.Struct("<III")
"""UInt8MultiArray after the CDR header: layout.dim count (0), layout.data_offset (0),
data length."""
_PREAMBLE = BATCH_MAGIC + bytes((BATCH_VERSION,))


class BatchEntry(NamedTuple):
    topic: str
    """The relative topic name (one of BATCH_TOPICS)."""
    message: bytes
    """The serialized message, as it would have been published on ``topic``."""


def decode_batch(buf: bytes) -> list[BatchEntry]:
    """A telemetry message's entries; LogError when it is not one of ours."""
    if len(buf) < len(CDR_LE_HEADER) + _MULTIARRAY.size or buf[:4] != CDR_LE_HEADER:
        raise LogError(f"a {len(buf)}-byte telemetry message is not little-endian CDR")
    dims, _offset, length = _MULTIARRAY.unpack_from(buf, 4)
    start = 4 + _MULTIARRAY.size
    if dims != 0 or start + length > len(buf):
        raise LogError(
            f"a {len(buf)}-byte telemetry message is not a batch "
            f"({dims} layout dimensions, {length} data bytes)"
        )
    data = memoryview(buf)[start : start + length]
    if bytes(data[: len(_PREAMBLE)]) != _PREAMBLE:
        raise LogError(
            f"a telemetry batch opens with {bytes(data[:5])!r}, not {_PREAMBLE!r} "
            f"(magic and version {BATCH_VERSION})"
        )
    entries: list[BatchEntry] = []
    offset = len(_PREAMBLE)
    while offset < len(data):
        if offset + _ENTRY.size > len(data):
            raise LogError(f"a telemetry batch ends inside an entry's head at byte {offset}")
        index, size = _ENTRY.unpack_from(data, offset)
        offset += _ENTRY.size
        if index >= len(BATCH_TOPICS):
            raise LogError(f"a telemetry batch names topic {index}, which is not one of ours")
        if offset + size > len(data):
            raise LogError(
                f"a telemetry batch's entry of {size} bytes at byte {offset} "
                f"runs past its end ({len(data)} bytes)"
            )
        entries.append(BatchEntry(BATCH_TOPICS[index], bytes(data[offset : offset + size])))
        offset += size
    return entries


def encode_batch(entries: list[BatchEntry]) -> bytes:
    """The telemetry message holding ``entries`` (the inverse of decode_batch)."""
    parts = [_PREAMBLE]
    for topic, message in entries:
        parts += (_ENTRY.pack(TOPIC_INDEX[topic], len(message)), message)
    return _message(b"".join(parts))


def _message(data: bytes) -> bytes:
    return CDR_LE_HEADER + _MULTIARRAY.pack(0, 0, len(data)) + data


class Batcher:
    """Collects a node's logger-only messages; publishes them N samples at a time.

    ``sender(topic)`` gives the callable that takes the place of that topic's
    ``publish``: it appends the message, and the batch goes out (through
    ``publish``) once every sender has had ``samples`` messages. ``flush`` sends
    what is collected (at the end of a run, before a hold, on a stop).
    """

    def __init__(self, samples: int, topics: tuple[str, ...], publish: Callable[[bytes], None]):
        if samples < 1:
            raise ValueError(f"a batch holds at least 1 sample, not {samples}")
        self._publish = publish
        self._parts: list[bytes] = [_PREAMBLE]
        self._limit = 1 + 2 * samples * len(topics)
        self.batches = 0
        self._heads = {topic: TOPIC_INDEX[topic] for topic in topics}

    def sender(self, topic: str) -> Callable[[bytes], None]:
        index = self._heads[topic]
        pack = _ENTRY.pack

        def send(message: bytes) -> None:
            parts = self._parts
            parts.append(pack(index, len(message)))
            parts.append(message)
            if len(parts) >= self._limit:
                self.flush()

        return send

    def flush(self) -> None:
        if len(self._parts) == 1:
            return
        data = b"".join(self._parts)
        self._parts = [_PREAMBLE]
        self._publish(_message(data))
        self.batches += 1

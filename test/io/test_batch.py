"""Batched telemetry (io/batch.py): every message comes back exactly, in order, and
anything that is not one of our batches is refused with what is wrong."""

from __future__ import annotations

import struct

import pytest

from precision_stage_ros.errors import LogError
from precision_stage_ros.io.batch import (
    BATCH_MAGIC,
    BATCH_TOPICS,
    BatchEntry,
    Batcher,
    decode_batch,
    encode_batch,
)
from precision_stage_ros.io.cdr import encode_time_only
from precision_stage_ros.io.messages import StatusRecord, message_shapes
from precision_stage_ros.io.topics import (
    CLOCK_TOPIC,
    ESTIMATES_TOPIC,
    STATE_TOPIC,
    STATUS_TOPIC,
)


def controller_messages(k: int) -> tuple[bytes, bytes]:
    shapes = message_shapes(("mass_kg", "damping_n_s_per_m"))
    t_ns = k * 100_000
    status = StatusRecord(k, 1e-6 * k, 0.0, 0.5, 0.5, 0.0, 0.0, False, True)
    return shapes.estimates(t_ns, (0.5 + k, 10.0)), shapes.status(t_ns, status.vector())


def test_a_batch_goes_out_when_every_topic_has_its_samples_and_holds_them_in_order():
    sent: list[bytes] = []
    batcher = Batcher(3, (ESTIMATES_TOPIC, STATUS_TOPIC), sent.append)
    estimates, status = batcher.sender(ESTIMATES_TOPIC), batcher.sender(STATUS_TOPIC)
    expected = []
    for k in range(7):
        est, st = controller_messages(k)
        estimates(est)
        status(st)
        expected += [BatchEntry(ESTIMATES_TOPIC, est), BatchEntry(STATUS_TOPIC, st)]
        # Full after 3 samples of both topics, not before.
        assert len(sent) == (k + 1) // 3
    batcher.flush()  # the 7th sample, alone
    batcher.flush()  # nothing left: nothing sent
    assert len(sent) == 3 and batcher.batches == 3
    got = [entry for message in sent for entry in decode_batch(message)]
    assert got == expected
    assert [len(decode_batch(message)) for message in sent] == [6, 6, 2]


@pytest.mark.rclpy
def test_a_batch_is_a_uint8_multi_array_that_ros_reads():
    rclpy_serialization = pytest.importorskip("rclpy.serialization")
    from std_msgs.msg import UInt8MultiArray

    entries = [
        BatchEntry(CLOCK_TOPIC, encode_time_only(123_456_789)),
        BatchEntry(STATE_TOPIC, message_shapes(()).state(5, (1e-3,), (2e-3,), (0.25,))),
    ]
    wire = encode_batch(entries)
    msg = rclpy_serialization.deserialize_message(wire, UInt8MultiArray)
    assert list(msg.layout.dim) == [] and msg.layout.data_offset == 0
    data = bytes(msg.data)
    assert data.startswith(BATCH_MAGIC)
    # And what ROS would serialize from that message is a batch of the same entries.
    assert decode_batch(rclpy_serialization.serialize_message(msg)) == entries


def test_the_topic_byte_is_an_index_into_the_declared_topics():
    # The wire format depends on this order: it may grow, never change.
    assert BATCH_TOPICS[:4] == (CLOCK_TOPIC, STATE_TOPIC, ESTIMATES_TOPIC, STATUS_TOPIC)


def _multiarray(data: bytes, dims: int = 0) -> bytes:
    return b"\x00\x01\x00\x00" + struct.pack("<III", dims, 0, len(data)) + data


@pytest.mark.parametrize(
    ("wire", "needle"),
    [
        (b"\x00\x01\x00", "not little-endian CDR"),
        (b"\x00\x00\x00\x00" + bytes(12), "not little-endian CDR"),
        (_multiarray(b"PSTB\x01", dims=1), "1 layout dimensions"),
        (b"\x00\x01\x00\x00" + struct.pack("<III", 0, 0, 99) + b"PSTB\x01", "99 data bytes"),
        (_multiarray(b"XXXX\x01"), "opens with b'XXXX"),
        (_multiarray(b"PSTB\x02"), "version 1"),
        (_multiarray(b"PSTB\x01\x00\x10"), "ends inside an entry's head"),
        (_multiarray(b"PSTB\x01" + struct.pack("<BI", 200, 0)), "names topic 200"),
        (_multiarray(b"PSTB\x01" + struct.pack("<BI", 0, 50) + bytes(10)), "runs past its end"),
    ],
)
def test_what_is_not_a_batch_is_refused_with_the_reason(wire, needle):
    with pytest.raises(LogError, match=needle):
        decode_batch(wire)


def test_an_empty_batch_has_no_entries():
    assert decode_batch(encode_batch([])) == []

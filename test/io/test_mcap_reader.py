"""The reader's fast path (messages by channel, through the indexes) reads what the
record-by-record walk reads, and steps aside where it cannot vouch for the file."""

from __future__ import annotations

import numpy as np
import pytest

from precision_stage_ros.app.cli import main
from precision_stage_ros.io.mcap_log import read_log
from precision_stage_ros.io.mcap_log_writer import McapLogWriter
from precision_stage_ros.io.mcap_reader import McapReader


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    path = tmp_path_factory.mktemp("reader") / "run.mcap"
    assert main(["simulate", "--mode", "adaptive", "--mcap", str(path)]) == 0
    return path


def walked(path):
    out: dict[int, list[tuple[int, bytes]]] = {}
    with McapReader(path) as reader:
        for channel, log_ns, data in reader.messages():
            out.setdefault(channel.id, []).append((log_ns, data))
        return out, list(reader.metadata)


def fast(path):
    with McapReader(path) as reader:
        found = reader.messages_by_channel()
        assert found is not None
        return {c: list(zip(m.log_ns.tolist(), m.as_bytes())) for c, m in found.items()}, list(
            reader.metadata
        )


def test_the_fast_path_reads_what_the_walk_reads(log):
    assert fast(log) == walked(log)


def test_mixed_sizes_and_records_beside_messages(tmp_path):
    # Messages of one channel in two sizes (a list, not rows), and a second channel.
    path = tmp_path / "mixed.mcap"
    writer = McapLogWriter(path)
    a = writer.add_topic("/a", "std_msgs/msg/UInt8MultiArray")
    b = writer.add_topic("/b", "std_msgs/msg/UInt8MultiArray")
    for i in range(300):
        writer.write(a, 1000 * i, bytes([0, 1, 0, 0]) + bytes(i % 3))
        writer.write(b, 1000 * i + 1, bytes([0, 1, 0, 0, i % 256]))
    writer.close()
    assert fast(path) == walked(path)
    with McapReader(path) as reader:
        found = reader.messages_by_channel()
        assert found is not None
        sizes = {m.channel.topic: (m.rows is not None) for m in found.values()}
    assert sizes == {"/a": False, "/b": True}


def test_a_damaged_file_is_left_to_the_walk(log, tmp_path):
    data = bytearray(log.read_bytes())
    data[len(data) // 2] ^= 0xFF  # the data section's CRC fails, whatever the byte was
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with McapReader(bad) as reader:
        assert reader.messages_by_channel() is None
        assert not reader.damage and not reader.metadata
    run = read_log(bad, allow_damage=True)  # the walk finds the damage and names it
    assert run.damage


def test_read_log_is_the_same_either_way(log, monkeypatch):
    fast_run = read_log(log)
    monkeypatch.setattr(McapReader, "messages_by_channel", lambda self, window=None: None)
    slow_run = read_log(log)
    assert fast_run.counts == slow_run.counts and fast_run.metadata == slow_run.metadata
    assert fast_run.parameter_events == slow_run.parameter_events
    for topic, series in slow_run.series.items():
        other = fast_run.series[topic]
        assert np.array_equal(series.stamp_ns, other.stamp_ns)
        for name in ("position", "velocity", "effort"):
            assert np.array_equal(getattr(series, name), getattr(other, name))


def _messages_by_mcap_library(path):
    """Per channel id, (log time, bytes) in file order: the mcap library's own reading."""
    from mcap.reader import make_reader

    out: dict[int, list[tuple[int, bytes]]] = {}
    with open(path, "rb") as handle:
        for _schema, channel, message in make_reader(handle).iter_messages(log_time_order=False):
            out.setdefault(channel.id, []).append((message.log_time, bytes(message.data)))
    return out


def fast_or_declined(path):
    """The fast path's messages, or None where it declines the file."""
    with McapReader(path) as reader:
        found = reader.messages_by_channel()
        if found is None:
            return None
        return {c: list(zip(m.log_ns.tolist(), m.as_bytes())) for c, m in found.items()}


@pytest.mark.parametrize("data_crc", [True, False], ids=["data CRC", "no data CRC"])
@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_a_file_the_mcap_librarys_own_writer_made_reads_alike(tmp_path, compression, data_crc):
    """Not only files of our own writer: the mcap library's, with each chunk compression,
    small chunks, three channels (one schemaless) interleaved, messages of every size
    from empty to larger than a chunk, and metadata. Without the data section's CRC
    (the library's default) nothing vouches for the indexes, so the fast path declines
    and the record-by-record walk reads it."""
    from mcap.writer import CompressionType, Writer

    rng = np.random.default_rng(7)
    path = tmp_path / f"{compression}.mcap"
    with open(path, "wb") as handle:
        writer = Writer(
            handle,
            chunk_size=4096,
            compression={
                "zstd": CompressionType.ZSTD,
                "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE,
            }[compression],
            enable_data_crcs=data_crc,
        )
        writer.start(profile="ros2", library="mcap-python test")
        schema = writer.register_schema(
            name="std_msgs/msg/UInt8MultiArray", encoding="ros2msg", data=b"uint8[] data"
        )
        channels = [
            writer.register_channel(topic=topic, message_encoding="cdr", schema_id=schema_id)
            for topic, schema_id in (("/a", schema), ("/b", schema), ("/raw", 0))
        ]
        t_ns = 1_000
        for i in range(600):
            t_ns += int(rng.integers(0, 5_000))
            size = int(rng.choice([0, 1, 7, 100, 5_000]))
            writer.add_message(
                channel_id=channels[i % 3],
                log_time=t_ns,
                publish_time=t_ns,
                data=rng.integers(0, 256, size, dtype=np.uint8).tobytes(),
                sequence=i,
            )
        writer.add_metadata("run", {"outcome": "complete"})
        writer.finish()
    expected = _messages_by_mcap_library(path)
    assert sum(len(m) for m in expected.values()) == 600
    messages, metadata = walked(path)
    assert messages == expected
    assert fast_or_declined(path) == (expected if data_crc else None)
    assert [(name, dict(values)) for name, values in metadata] == [("run", {"outcome": "complete"})]


def test_a_bag_rosbags_wrote_reads_alike(tmp_path):
    """A rosbag2 bag in MCAP storage as rosbags writes it (as a user's own recording
    might come): the same messages as rosbags' reader gives, and read_log decodes them."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    JointState = store.types["sensor_msgs/msg/JointState"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    bag = tmp_path / "bag"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection(
            "/stage/encoder", JointState.__msgtype__, typestore=store
        )
        for k in range(250):
            t_ns = k * 100_000
            message = JointState(
                header=Header(stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id=""),
                name=["stage"],
                position=np.array([1e-7 * k]),
                velocity=np.array([], dtype=float),
                effort=np.array([], dtype=float),
            )
            writer.write(connection, t_ns, store.serialize_cdr(message, JointState.__msgtype__))
    with Reader(bag) as reader:
        expected = [(t_ns, bytes(raw)) for _c, t_ns, raw in reader.messages()]
    (path,) = bag.glob("*.mcap")
    messages, _metadata = walked(path)
    assert list(messages.values()) == [expected]
    # rosbags writes no summary section (no indexes to vouch for): the walk reads it.
    assert fast_or_declined(path) is None
    encoder = read_log(path).joint_states("/stage/encoder")
    assert encoder.stamp_ns.tolist() == [t for t, _ in expected]
    assert encoder.position[:, 0].tolist() == [1e-7 * k for k in range(250)]

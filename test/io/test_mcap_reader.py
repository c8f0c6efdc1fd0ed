"""The reader's fast path (messages by channel, through the indexes) reads what the
record-by-record walk reads, and steps aside where it cannot vouch for the file."""

from __future__ import annotations

import numpy as np
import pytest

from precision_stage_ros.app.cli import main
from precision_stage_ros.io.mcap_log import McapLogWriter, read_log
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

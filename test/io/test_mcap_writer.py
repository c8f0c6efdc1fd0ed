"""The chunked MCAP writer against the mcap package's readers: indexed and
streamed, with CRCs checked, for every compression the logger offers."""

from __future__ import annotations

import zlib

import pytest

from precision_stage_ros.io.cdr import JointStateEncoder
from precision_stage_ros.io.mcap_log import read_log
from precision_stage_ros.io.mcap_log_writer import McapLogWriter


def _write(path, compression, chunk_size=2048):
    writer = McapLogWriter(path, compression=compression, chunk_size_bytes=chunk_size)
    encode = JointStateEncoder(name=["stage_x"], positions=1).encode
    a = writer.add_topic("/stage/encoder", "sensor_msgs/msg/JointState")
    b = writer.add_topic("/controller/command", "sensor_msgs/msg/JointState")
    writer.add_parameters("stage", {"mass_kg": 0.65})
    sent = []
    for k in range(500):
        t = k * 100_000
        for channel in (a, b):
            data = encode(t, (1e-7 * k + channel,))
            writer.write(channel, t, data)
            sent.append((channel, t, data))
        if k == 250:
            writer.add_metadata("mid-run", {"sample": "250"})
    writer.close()
    return sent


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_indexed_and_streamed_readers_agree(tmp_path, compression):
    from mcap.reader import NonSeekingReader, SeekingReader

    path = tmp_path / f"{compression}.mcap"
    sent = _write(path, compression)
    with open(path, "rb") as f:
        reader = SeekingReader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(sent) == 1000
        assert summary.statistics.channel_message_counts == {1: 500, 2: 500}
        assert summary.statistics.message_start_time == 0
        assert summary.statistics.message_end_time == 499 * 100_000
        assert len(summary.chunk_indexes) == summary.statistics.chunk_count > 1
        assert {c.compression for c in summary.chunk_indexes} == {
            "" if compression == "none" else compression
        }
        assert [c.topic for c in summary.channels.values()] == [
            "/stage/encoder",
            "/controller/command",
        ]
        got = [
            (m.channel_id, m.log_time, m.data)
            for _, _, m in reader.iter_messages(log_time_order=True)
        ]
        assert sorted(got, key=lambda r: (r[1], r[0])) == got
        assert sorted(got) == sorted(sent)
        # The message indexes locate every message of a time window.
        window = list(reader.iter_messages(starting_at=100 * 100_000, ending_before=110 * 100_000))
        assert len(window) == 2 * 10
        names = [m.name for m in reader.iter_metadata()]
        assert names == ["stage", "mid-run", "rosbag2"]
    with open(path, "rb") as f:
        streamed = [
            (m.channel_id, m.log_time, m.data)
            for _, _, m in NonSeekingReader(f, validate_crcs=True).iter_messages()
        ]
    assert streamed == sent


def test_footer_crc_covers_the_summary(tmp_path):
    path = tmp_path / "crc.mcap"
    _write(path, "zstd")
    data = path.read_bytes()
    footer = data[-8 - 29 : -8]
    assert footer[0] == 0x02
    summary_start = int.from_bytes(footer[9:17], "little")
    crc = int.from_bytes(footer[25:29], "little")
    assert crc == zlib.crc32(data[summary_start : -8 - 4])


def test_a_cut_file_keeps_its_channels_and_whole_chunks(tmp_path):
    path = tmp_path / "cut.mcap"
    _write(path, "zstd")
    cut = tmp_path / "cut-short.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    run = read_log(cut)
    assert not run.complete
    assert set(run.topics) == {"/stage/encoder", "/controller/command"}
    assert 0 < run.counts["/stage/encoder"] < 500


def test_message_indexes_point_at_their_messages(tmp_path):
    import struct

    import zstandard
    from mcap.records import Chunk, MessageIndex
    from mcap.stream_reader import StreamReader

    path = tmp_path / "index.mcap"
    sent = _write(path, "zstd")
    checked = 0
    records = b""
    with open(path, "rb") as f:
        for record in StreamReader(f, emit_chunks=True).records:
            if isinstance(record, Chunk):
                records = zstandard.ZstdDecompressor().decompress(
                    record.data, max_output_size=record.uncompressed_size
                )
                assert zlib.crc32(records) == record.uncompressed_crc
            elif isinstance(record, MessageIndex):
                for log_time, offset in record.records:
                    opcode, _length, channel, _seq, logged = struct.unpack_from(
                        "<BQHIQ", records, offset
                    )
                    assert (opcode, channel, logged) == (0x05, record.channel_id, log_time)
                    checked += 1
    assert checked == len(sent)


def _rows_and_messages(path, chunk_size, rows, before, *, by_rows):
    """The same messages written one by one, or as rows: ``before`` messages one by
    one first (a chunk already open), then ``rows`` rows of three channels of
    different sizes, then one more message."""
    import numpy as np

    writer = McapLogWriter(path, chunk_size_bytes=chunk_size)
    channels = [writer.add_topic(f"/t{j}", "sensor_msgs/msg/JointState") for j in range(3)]
    encoders = [JointStateEncoder(name=["a"] * (j + 1), positions=j + 1) for j in range(3)]
    for k in range(before):
        writer.write(channels[1], 7 * k, encoders[1].encode(7 * k, (1.0, 2.0)))
    rng = np.random.default_rng(20261221)
    # Log times out of order and repeated, as a chunk's start and end must still come right.
    times = (10_000 + rng.integers(0, 50, rows) * 1000).astype(np.int64)
    values = [rng.standard_normal((rows, j + 1)) for j in range(3)]
    if by_rows:
        payloads = [e.encode_many(times, v) for e, v in zip(encoders, values)]
        writer.write_rows(channels, times, payloads)
    else:
        for k in range(rows):
            for c, e, v in zip(channels, encoders, values):
                writer.write(c, int(times[k]), e.encode(int(times[k]), tuple(v[k])))
    writer.write(channels[0], 5, encoders[0].encode(5, (0.5,)))
    writer.close()
    return path.read_bytes()


@pytest.mark.parametrize(
    ("chunk_size", "rows", "before"),
    [
        (1 << 20, 300, 0),  # all in one chunk
        (2048, 300, 0),  # chunks split inside rows
        (2048, 300, 5),  # a chunk already open when the rows come
        (200, 40, 3),  # a chunk per message or two
        (0, 10, 2),  # every message its own chunk
        (2048, 0, 4),  # no rows at all
    ],
)
def test_rows_are_the_messages_one_by_one_byte_for_byte(tmp_path, chunk_size, rows, before):
    # The reference is the per-message path (struct packs, one call a message); the
    # rows path lays out numpy records and finds the chunk splits by search.
    # (One name in two folders: the file's name is in its rosbag2 metadata.)
    (tmp_path / "a").mkdir(), (tmp_path / "b").mkdir()
    one_by_one = _rows_and_messages(tmp_path / "a/x.mcap", chunk_size, rows, before, by_rows=False)
    as_rows = _rows_and_messages(tmp_path / "b/x.mcap", chunk_size, rows, before, by_rows=True)
    assert as_rows == one_by_one


def test_rows_refuse_what_they_cannot_write(tmp_path):
    import numpy as np

    writer = McapLogWriter(tmp_path / "x.mcap")
    a = writer.add_topic("/a", "std_msgs/msg/UInt64")
    with pytest.raises(ValueError, match="once each"):
        writer.write_rows([a, a], [0], [np.zeros((1, 12), np.uint8)] * 2)
    with pytest.raises(ValueError, match="uint8"):
        writer.write_rows([a], [0, 1], [np.zeros((1, 12), np.uint8)])
    writer.close()

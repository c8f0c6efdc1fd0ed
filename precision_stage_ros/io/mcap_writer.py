"""A chunked MCAP writer with a fast path per message (ROS-free).

The logger writes six messages per sample; with the ``mcap`` package's writer,
which builds each record from small Python objects and writes, that cost about
7 µs per message here, all of it CPU the closed loop's two processes need. This
writer appends each message record to the open chunk with one ``struct`` pack,
and keeps the per-channel message index in ``array``\\ s. A simulation's messages,
known whole, go as rows (:meth:`ChunkedMcapWriter.add_rows`): numpy lays out their
records, and the file is byte for byte the one the per-message path writes.

It writes what the MCAP specification calls a chunked, indexed file: header;
schema, channel and metadata records in the data section (outside chunks, so a
file cut short keeps every channel definition); chunks, each followed by its
message indexes; data end, with the CRC of every byte before it; a summary with
the schemas, channels, statistics, chunk and metadata indexes and the summary
offsets; the footer with its CRC. Schemas and channels are written once
registered, before any message of theirs.
"""

from __future__ import annotations

import zlib
from array import array
from collections.abc import Callable, Mapping, Sequence
from typing import IO, Any

import numpy as np
import numpy.typing as npt

from . import mcap_records as rec
from .mcap_records import MAGIC, Opcode

_MESSAGE_BODY = rec.MESSAGE_RECORD.size - rec.RECORD_HEAD.size  # a message body's fixed part


def _string(text: str) -> bytes:
    data = text.encode("utf-8")
    return rec.U32.pack(len(data)) + data


def _string_map(values: Mapping[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in sorted(values.items()))
    return rec.U32.pack(len(body)) + body


def _record(opcode: Opcode, body: bytes) -> bytes:
    return rec.RECORD_HEAD.pack(opcode, len(body)) + body


# The per-message pack, with its opcode, bound once: the logger's hot path (looking
# the method up on a Fields instance each call cost ~8 % per message, measured).
_PACK_MESSAGE, _MESSAGE = rec.MESSAGE_RECORD.pack, int(Opcode.MESSAGE)
# MESSAGE_RECORD's fields as numpy types, for add_rows' structured records.
_HEAD_DTYPE = {
    name: np.dtype("<" + code)
    for name, code in zip(rec.MESSAGE_RECORD.names, rec.MESSAGE_RECORD.format[1:], strict=True)
}


def _compressor(compression: str) -> Callable[[bytes], bytes]:
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdCompressor().compress
    if compression == "lz4":
        import lz4.frame  # type: ignore[import-untyped]

        compress: Callable[[bytes], bytes] = lz4.frame.compress
        return compress
    if compression == "":
        return bytes
    raise ValueError(f"unsupported chunk compression {compression!r}")


class ChunkedMcapWriter:
    """Write an MCAP file to ``stream`` (binary, positioned at its start)."""

    def __init__(self, stream: IO[bytes], *, chunk_size: int = 1 << 20, compression: str = "zstd"):
        self._out = stream
        self._chunk_size = chunk_size
        self._compression = compression
        self._compress = _compressor(compression)
        self._position = 0
        self._crc = 0  # of every byte written so far: the data section's CRC at DataEnd
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._channel_counts: dict[int, int] = {}
        self._message_count = 0
        self._start_time: int | None = None
        self._end_time = 0
        self._chunk = bytearray()
        self._chunk_start = 0
        self._chunk_end = 0
        self._index: dict[int, array[int]] = {}  # channel → (log time, offset) pairs

    def _write(self, data: bytes) -> None:
        self._out.write(data)
        self._position += len(data)
        self._crc = zlib.crc32(data, self._crc)

    def start(self, profile: str, library: str) -> None:
        self._write(MAGIC + _record(Opcode.HEADER, _string(profile) + _string(library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = len(self._schemas) + 1
        record = _record(
            Opcode.SCHEMA,
            rec.SCHEMA.pack(schema_id)
            + _string(name)
            + _string(encoding)
            + rec.U32.pack(len(data))
            + data,
        )
        self._schemas.append(record)
        self._write(record)
        return schema_id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: Mapping[str, str]
    ) -> int:
        channel_id = len(self._channels) + 1
        record = _record(
            Opcode.CHANNEL,
            rec.CHANNEL.pack(channel_id, schema_id)
            + _string(topic)
            + _string(message_encoding)
            + _string_map(metadata),
        )
        self._channels.append(record)
        self._channel_counts[channel_id] = 0
        self._write(record)
        return channel_id

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        chunk = self._chunk
        if not chunk:
            self._chunk_start = self._chunk_end = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = array("Q")
        index.append(log_time)
        index.append(len(chunk))
        chunk += _PACK_MESSAGE(
            _MESSAGE, _MESSAGE_BODY + len(data), channel_id, sequence, log_time, publish_time
        )
        chunk += data
        self._channel_counts[channel_id] += 1
        if len(chunk) >= self._chunk_size:
            self._finish_chunk()

    def add_rows(
        self,
        channel_ids: Sequence[int],
        log_times: npt.ArrayLike,
        payloads: Sequence[npt.NDArray[np.uint8]],
        sequences: Sequence[int],
    ) -> None:
        """Rows of messages, as a simulation leaves them: row k is one message on each
        of ``channel_ids`` in turn, each at ``log_times[k]`` (its publish time too),
        with the bytes of row k of that channel's (n, size) ``payloads`` array, and
        sequence number ``sequences[j] + k``. The file is byte for byte the one
        :meth:`add_message` writes called in that order (the same chunks, split after
        the same message, and the same indexes), at numpy's speed, not Python's: the
        rows are laid out as one structured array of message records."""
        times = np.asarray(log_times, dtype=np.uint64).reshape(-1)
        n, m = len(times), len(channel_ids)
        if len(payloads) != m or len(sequences) != m or len(set(channel_ids)) != m:
            raise ValueError(
                "add_rows: one payload array and sequence start per channel, once each"
            )
        if any(p.ndim != 2 or p.shape[0] != n or p.dtype != np.uint8 for p in payloads):
            raise ValueError("add_rows: each payload array is (rows, bytes) of uint8")
        if n == 0 or m == 0:
            return
        if any(start < 0 or start + n > 2**32 for start in sequences):
            raise ValueError("add_rows: a sequence number does not fit the record's uint32")
        head = [(name, _HEAD_DTYPE[name]) for name in rec.MESSAGE_RECORD.names]
        fields: list[tuple[Any, ...]] = []
        for j, payload in enumerate(payloads):
            fields += [(f"{name}{j}", dtype) for name, dtype in head]
            fields.append((f"data{j}", np.uint8, (payload.shape[1],)))
        rows = np.empty(n, dtype=np.dtype(fields))  # packed: no padding between fields
        for j, (channel_id, payload) in enumerate(zip(channel_ids, payloads, strict=True)):
            rows[f"opcode{j}"] = _MESSAGE
            rows[f"length{j}"] = _MESSAGE_BODY + payload.shape[1]
            rows[f"channel_id{j}"] = channel_id
            rows[f"sequence{j}"] = np.arange(sequences[j], sequences[j] + n, dtype=np.uint32)
            rows[f"log_time{j}"] = times
            rows[f"publish_time{j}"] = times
            rows[f"data{j}"] = payload
        flat = rows.view(np.uint8).reshape(-1)
        sizes = np.array([rec.MESSAGE_RECORD.size + p.shape[1] for p in payloads])
        row_size = int(sizes.sum())
        # Message i (row i // m, channel i % m): where its record ends in flat.
        ends = (np.arange(n)[:, None] * row_size + np.cumsum(sizes)[None, :]).reshape(-1)
        starts = ends - np.tile(sizes, n)
        channel_of = np.tile(np.asarray(channel_ids, dtype=np.uint64), n)
        first = 0  # the first message not yet in a chunk
        while first < n * m:
            # add_message finishes the chunk after the message that fills it.
            room = self._chunk_size - len(self._chunk)
            last = int(np.searchsorted(ends, int(starts[first]) + room, side="left"))
            last = min(max(last, first), n * m - 1)
            self._append_messages(flat, starts, ends, channel_of, times, first, last, m)
            first = last + 1
        for channel_id in channel_ids:
            self._channel_counts[channel_id] += n

    def _append_messages(
        self,
        flat: npt.NDArray[np.uint8],
        starts: npt.NDArray[np.int64],
        ends: npt.NDArray[np.int64],
        channel_of: npt.NDArray[np.uint64],
        times: npt.NDArray[np.uint64],
        first: int,
        last: int,
        m: int,
    ) -> None:
        """Messages first..last of add_rows' into the open chunk (finished if full)."""
        span_times = times[first // m : last // m + 1]
        low, high = int(span_times.min()), int(span_times.max())
        if not self._chunk:
            self._chunk_start, self._chunk_end = low, high
        else:
            self._chunk_start = min(self._chunk_start, low)
            self._chunk_end = max(self._chunk_end, high)
        base = len(self._chunk) - int(starts[first])
        channels = channel_of[first : last + 1]
        offsets = starts[first : last + 1] + base
        message_times = times[np.arange(first, last + 1) // m]
        for channel_id in np.unique(channels).tolist():
            mine = channels == channel_id
            pairs = np.empty((int(mine.sum()), 2), dtype="<u8")
            pairs[:, 0] = message_times[mine]
            pairs[:, 1] = offsets[mine]
            index = self._index.get(channel_id)
            if index is None:
                index = self._index[channel_id] = array("Q")
            index.frombytes(pairs.tobytes())
        self._chunk += flat[int(starts[first]) : int(ends[last])].data
        if len(self._chunk) >= self._chunk_size:
            self._finish_chunk()

    def message_time_range(self) -> tuple[int, int] | None:
        """(first, last) log time of the messages so far, or None before any."""
        start, end = self._start_time, self._end_time
        if self._chunk:
            start = self._chunk_start if start is None else min(start, self._chunk_start)
            end = max(end, self._chunk_end)
        return None if start is None else (start, end)

    def _finish_chunk(self) -> None:
        if not self._chunk:
            return
        records = bytes(self._chunk)
        compressed = self._compress(records)
        chunk_offset = self._position
        chunk = _record(
            Opcode.CHUNK,
            rec.CHUNK.pack(self._chunk_start, self._chunk_end, len(records), zlib.crc32(records))
            + _string(self._compression)
            + rec.U64.pack(len(compressed))
            + compressed,
        )
        self._write(chunk)
        index_offsets = bytearray()
        index_start = self._position
        for channel_id in sorted(self._index):
            pairs = self._index[channel_id]
            index_offsets += rec.CHANNEL_OFFSET.pack(channel_id, self._position)
            # The pairs are MESSAGE_INDEX_ENTRY's fields, (log time, offset), as u64s.
            entries = pairs.tobytes()
            self._write(
                _record(
                    Opcode.MESSAGE_INDEX, rec.MESSAGE_INDEX.pack(channel_id, len(entries)) + entries
                )
            )
        self._chunk_indexes.append(
            _record(
                Opcode.CHUNK_INDEX,
                rec.CHUNK_INDEX.pack(self._chunk_start, self._chunk_end, chunk_offset, len(chunk))
                + rec.U32.pack(len(index_offsets))
                + bytes(index_offsets)
                + rec.U64.pack(self._position - index_start)
                + _string(self._compression)
                + rec.CHUNK_SIZES.pack(len(compressed), len(records)),
            )
        )
        count = sum(len(pairs) for pairs in self._index.values()) // 2
        self._message_count += count
        if self._start_time is None or self._chunk_start < self._start_time:
            self._start_time = self._chunk_start
        self._end_time = max(self._end_time, self._chunk_end)
        self._chunk = bytearray()
        self._index = {}

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        offset = self._position
        record = _record(Opcode.METADATA, _string(name) + _string_map(values))
        self._write(record)
        self._metadata_indexes.append(
            _record(
                Opcode.METADATA_INDEX, rec.METADATA_INDEX.pack(offset, len(record)) + _string(name)
            )
        )

    def finish(self) -> None:
        self._finish_chunk()
        self._write(_record(Opcode.DATA_END, rec.DATA_END.pack(self._crc)))
        summary_start = self._position
        summary = bytearray()
        offsets = bytearray()

        def group(opcode: Opcode, records: list[bytes]) -> None:
            if records:
                offsets.extend(
                    _record(
                        Opcode.SUMMARY_OFFSET,
                        rec.SUMMARY_OFFSET.pack(
                            opcode, summary_start + len(summary), sum(len(r) for r in records)
                        ),
                    )
                )
                for r in records:
                    summary.extend(r)

        counts = b"".join(rec.CHANNEL_COUNT.pack(c, n) for c, n in self._channel_counts.items())
        statistics = _record(
            Opcode.STATISTICS,
            rec.STATISTICS.pack(
                self._message_count,
                len(self._schemas),
                len(self._channels),
                0,
                len(self._metadata_indexes),
                len(self._chunk_indexes),
                self._start_time or 0,
                self._end_time,
            )
            + rec.U32.pack(len(counts))
            + counts,
        )
        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [statistics])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + len(summary)
        summary += offsets
        # The summary CRC covers the summary and the footer up to the CRC itself.
        footer_head = rec.FOOTER_RECORD.pack(
            Opcode.FOOTER, rec.FOOTER.size, summary_start, summary_offset_start, 0
        )[: -rec.U32.size]
        crc = zlib.crc32(footer_head, zlib.crc32(bytes(summary)))
        self._write(bytes(summary) + footer_head + rec.U32.pack(crc) + MAGIC)

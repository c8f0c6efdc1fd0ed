"""Reading an MCAP file with every checksum checked (ROS-free).

The counterpart of :mod:`precision_stage_ros.mcap_writer`, with the records of the
MCAP specification named as there. A log is a measurement: a flipped bit that
changed one force or one parameter would give other figures that look right,
so nothing is taken from a part of the file whose checksum disagrees.

- When the footer's summary CRC matches, the summary is trusted: its schemas
  and channels, and its chunk and metadata indexes, which say where every chunk
  and metadata record is. A damaged record length in the data section then
  cannot hide the records after it.
- Otherwise (a writer that was killed leaves no summary) the data section is
  scanned front to back.
- Every chunk's records are checked against the chunk's CRC before one message
  of it is used; a chunk that fails is :class:`Damage`, named by its place, its
  log-time range and the topics its message indexes list.
- The data section (everything before the DataEnd record) is checked against
  the DataEnd CRC. When it fails and no chunk did, the damage is in a record
  outside the chunks. An index record (or a copy of a channel) is rebuilt from
  what it indexes (or from the summary); when the data section's CRC matches
  with those rebuilt, they were all that was damaged, and nothing is lost.
  Otherwise the damage is in a record nothing can check (a parameter or run
  record, the header) and the whole data section is Damage.

What to do about damage is the caller's choice (:func:`read_log` refuses unless
asked to read the rest).
"""

from __future__ import annotations

import mmap
import struct
import zlib
from array import array
from collections.abc import Generator, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import LogError
from . import mcap_records as rec
from .mcap_records import MAGIC, Opcode

CHANNEL, CHUNK, CHUNK_INDEX = Opcode.CHANNEL, Opcode.CHUNK, Opcode.CHUNK_INDEX
DATA_END, FOOTER, MESSAGE, METADATA = (
    Opcode.DATA_END,
    Opcode.FOOTER,
    Opcode.MESSAGE,
    Opcode.METADATA,
)
MESSAGE_INDEX, METADATA_INDEX, SCHEMA = Opcode.MESSAGE_INDEX, Opcode.METADATA_INDEX, Opcode.SCHEMA

_RECORD_HEAD = rec.RECORD_HEAD
_FAULT_AROUND = 64 << 10
"""A fault in a file mapping maps this much around it (Linux's fault_around_bytes)."""
_RELEASE_BLOCK = 64 << 20
"""The data section's CRC is computed over blocks of this size, each let go after."""
_FOOTER = rec.FOOTER_RECORD
_DATA_END_SIZE = _RECORD_HEAD.size + rec.DATA_END.size
# The largest chunk this reader inflates: a damaged size field must not ask for more.
MAX_CHUNK_BYTES = 1 << 31


class _Malformed(Exception):
    """A record that does not parse (an internal signal, turned into Damage or LogError)."""


class _Cursor:
    """Little-endian fields of one record body, in order, with bounds checked."""

    def __init__(self, data: bytes | mmap.mmap, start: int = 0, end: int | None = None):
        self.data = data
        self.at = start
        self.end = len(data) if end is None else end

    def take(self, size: int) -> memoryview:
        if size < 0 or self.at + size > self.end:
            raise _Malformed(f"a field of {size} bytes runs past its record")
        view = memoryview(self.data)[self.at : self.at + size]
        self.at += size
        return view

    def unpack(self, fmt: struct.Struct) -> tuple[int, ...]:
        return fmt.unpack(self.take(fmt.size))

    def u16(self) -> int:
        return int(self.unpack(_U16)[0])

    def u32(self) -> int:
        return int(self.unpack(_U32)[0])

    def u64(self) -> int:
        return int(self.unpack(_U64)[0])

    def string(self) -> str:
        try:
            return str(self.take(self.u32()), "utf-8")
        except UnicodeDecodeError:
            raise _Malformed("a string is not UTF-8") from None

    def blob(self) -> bytes:
        return bytes(self.take(self.u32()))

    def string_map(self) -> dict[str, str]:
        size = self.u32()
        body = _Cursor(self.data, self.at, self.at + size)
        if body.end > self.end:
            raise _Malformed("a map runs past its record")
        values = {}
        while body.at < body.end:
            key = body.string()
            values[key] = body.string()
        self.at = body.end
        return values


_U16, _U32, _U64 = rec.U16, rec.U32, rec.U64


@dataclass(frozen=True)
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass(frozen=True)
class ChunkIndex:
    """Where one chunk is and what it holds (from the summary, or from the chunk's
    own header and the message indexes after it when scanning)."""

    offset: int
    length: int
    start_ns: int
    end_ns: int
    message_counts: dict[int, int] = field(default_factory=dict)
    """channel id → messages, from the chunk's message indexes (empty when unknown)."""
    message_index_offsets: dict[int, int] = field(default_factory=dict)


@dataclass(frozen=True)
class Damage:
    """A part of the file whose checksum disagrees, or that cannot be parsed."""

    place: str
    """Where, in words: "chunk 3 of 12 (bytes 1052672..2101012)"."""
    reason: str
    start_ns: int | None = None
    end_ns: int | None = None
    topics: tuple[str, ...] = ()
    messages: int | None = None
    """How many messages are lost with it, when the indexes say."""
    lost: bool = True
    """False for damage to a record the data does not depend on (an index, the
    summary, a copy of a channel), when the file's checksums prove that is all."""

    def describe(self) -> str:
        parts = [self.place]
        if self.start_ns is not None and self.end_ns is not None:
            parts.append(f"log time {self.start_ns / 1e9:.6f}..{self.end_ns / 1e9:.6f} s")
        if self.topics:
            parts.append("topics " + ", ".join(self.topics))
        if self.messages is not None:
            parts.append(f"{self.messages} messages")
        return f"{'; '.join(parts)}: {self.reason}" + (
            "" if self.lost else " (nothing is lost: the data's own checksums match)"
        )


def _parse_schema(body: _Cursor) -> Schema:
    return Schema(id=body.u16(), name=body.string(), encoding=body.string(), data=body.blob())


def _parse_channel(body: _Cursor) -> Channel:
    return Channel(
        id=body.u16(),
        schema_id=body.u16(),
        topic=body.string(),
        message_encoding=body.string(),
        metadata=body.string_map(),
    )


def _parse_chunk_index(body: _Cursor) -> ChunkIndex:
    start_ns, end_ns, offset, length = body.unpack(_CHUNK_INDEX_HEAD)
    size = body.u32()
    if body.at + size > body.end:
        raise _Malformed("a map runs past its record")
    offsets = _Cursor(body.data, body.at, body.at + size)
    index_offsets = {}
    while offsets.at < offsets.end:
        channel_id = offsets.u16()
        index_offsets[channel_id] = offsets.u64()
    body.at = offsets.end
    return ChunkIndex(
        offset=offset,
        length=length,
        start_ns=start_ns,
        end_ns=end_ns,
        message_index_offsets=index_offsets,
    )


_CHUNK_INDEX_HEAD = rec.CHUNK_INDEX
_CHUNK_HEAD = rec.CHUNK
_MESSAGE_HEAD = rec.MESSAGE


def _inflate(compression: str, data: memoryview, size: int) -> bytes:
    if size > MAX_CHUNK_BYTES:
        raise _Malformed(f"its uncompressed size ({size} bytes) is beyond any chunk")
    try:
        if compression == "":
            out = bytes(data)
        elif compression == "zstd":
            import zstandard

            out = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        elif compression == "lz4":
            import lz4.frame  # type: ignore[import-untyped]

            out = lz4.frame.decompress(bytes(data))
        else:
            raise _Malformed(f"unknown chunk compression {compression!r}")
    except _Malformed:
        raise
    except Exception as exc:  # zstd and lz4 raise errors of their own kinds
        raise _Malformed(f"it does not decompress ({exc})") from None
    if len(out) != size:
        raise _Malformed(f"it decompresses to {len(out)} bytes, not the {size} it declares")
    return out


class McapReader:
    """One MCAP file, mapped read-only. Iterate :meth:`messages` once; the records
    outside chunks (schemas, channels, metadata) are complete after that, and so
    are :attr:`damage` and :attr:`problem`."""

    def __init__(self, path: Path):
        self.path = path
        try:
            with path.open("rb") as handle:
                size = path.stat().st_size
                self._data: bytes | mmap.mmap = (
                    mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ) if size else b""
                )
        except OSError as exc:
            raise LogError(f"cannot read log {str(path)!r}: {exc.strerror}") from None
        except ValueError as exc:  # not a regular file (a directory, a pipe)
            raise LogError(f"cannot read log {str(path)!r}: {exc}") from None
        if bytes(self._data[: len(MAGIC)]) != MAGIC:
            raise LogError(f"{str(path)!r} is not an MCAP file")
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: list[tuple[str, dict[str, str]]] = []
        self.damage: list[Damage] = []
        self.problem = ""
        """Why the file is not whole ("" when it is): it ends early."""
        self.reached_data_end = False
        self.summary_used = False
        self._chunks: list[ChunkIndex] = []
        self._metadata_at: list[tuple[int, int, str]] = []
        self._data_end = -1
        self._summary_problem = ""
        self._summary_records: dict[tuple[int, int], bytes] = {}  # (opcode, id) → record
        self._rebuilt: list[tuple[int, bytes, str]] = []  # (offset, record as written, what)
        self._check_indexes = False
        self._whole: bool | None = None
        self._read_summary()

    def close(self) -> None:
        if isinstance(self._data, mmap.mmap):
            self._data.close()

    def __enter__(self) -> McapReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the summary -------------------------------------------------------

    def _has_footer(self) -> bool:
        data = self._data
        return len(data) >= len(MAGIC) + _FOOTER.size and (bytes(data[-len(MAGIC) :]) == MAGIC)

    @property
    def has_footer(self) -> bool:
        """Whether the file ends with a footer and the closing magic (a file cut short
        after its data, even by one byte, does not)."""
        return self._has_footer()

    @property
    def size(self) -> int:
        return len(self._data)

    def _read_summary(self) -> None:
        """Take the summary when its CRC is present and matches; else leave a scan."""
        if not self._has_footer():
            return
        data = self._data
        footer_at = len(data) - len(MAGIC) - _FOOTER.size
        opcode, length, summary_start, _, crc = _FOOTER.unpack_from(data, footer_at)
        if opcode != FOOTER or length != _FOOTER.size - _RECORD_HEAD.size:
            self._summary_problem = "its footer is damaged"
            return
        if summary_start == 0:
            return  # a file written without a summary
        if crc == 0 or not len(MAGIC) < summary_start <= footer_at:
            self._summary_problem = (
                "its summary has no CRC" if crc == 0 else ("its footer is damaged")
            )
            return
        if zlib.crc32(memoryview(data)[summary_start : len(data) - len(MAGIC) - 4]) != crc:
            self._summary_problem = "its summary's CRC does not match"
            self.damage.append(
                Damage(
                    place=f"the summary (bytes {summary_start}..{len(data)})",
                    reason="its CRC does not match; the file was read by scanning instead",
                    lost=False,
                )
            )
            return
        data_end = summary_start - _DATA_END_SIZE
        if data_end < len(MAGIC) or _RECORD_HEAD.unpack_from(data, data_end) != (DATA_END, 4):
            self._summary_problem = "no DataEnd record precedes its summary"
            return
        try:
            self._parse_summary(summary_start, footer_at)
        except _Malformed as exc:
            self._summary_problem = f"its summary does not parse ({exc})"
            self.schemas, self.channels, self._chunks, self._metadata_at = {}, {}, [], []
            return
        self._data_end = data_end
        self.summary_used = True

    def _parse_summary(self, start: int, end: int) -> None:
        data = self._data
        at = start
        while at < end:
            opcode, length = self._head(at, end)
            body = _Cursor(data, at + _RECORD_HEAD.size, at + _RECORD_HEAD.size + length)
            if opcode == SCHEMA:
                schema = _parse_schema(body)
                self.schemas[schema.id] = schema
                self._summary_records[SCHEMA, schema.id] = bytes(data[at : body.end])
            elif opcode == CHANNEL:
                channel = _parse_channel(body)
                self.channels[channel.id] = channel
                self._summary_records[CHANNEL, channel.id] = bytes(data[at : body.end])
            elif opcode == CHUNK_INDEX:
                self._chunks.append(_parse_chunk_index(body))
            elif opcode == METADATA_INDEX:
                offset, size = body.u64(), body.u64()
                self._metadata_at.append((offset, size, body.string()))
            at = body.end
        self._chunks.sort(key=lambda c: c.offset)

    def _head(self, at: int, end: int) -> tuple[int, int]:
        if at + _RECORD_HEAD.size > end:
            raise _Malformed(f"a record head at byte {at} runs past the end")
        opcode, length = _RECORD_HEAD.unpack_from(self._data, at)
        if at + _RECORD_HEAD.size + length > end:
            raise _Malformed(
                f"the record at byte {at} (opcode {opcode:#04x}, {length} bytes) runs past the end"
            )
        return opcode, length

    # -- messages ----------------------------------------------------------

    def messages(self) -> Iterator[tuple[Channel, int, bytes]]:
        """(channel, log time in ns, serialized message), in file order, from the
        chunks (and records) whose checksums agree."""
        if self.summary_used:
            yield from self._indexed()
        else:
            yield from self._scanned()

    def _data_section_crc_ok(self, data_end: int) -> bool:
        crc = int(_U32.unpack_from(self._data, data_end + _RECORD_HEAD.size)[0])
        if crc == 0:
            return True
        computed = 0
        view = memoryview(self._data)
        for start in range(0, data_end, _RELEASE_BLOCK):
            end = min(start + _RELEASE_BLOCK, data_end)
            computed = zlib.crc32(view[start:end], computed)
            self._release(start, end)
        view.release()
        return computed == crc

    def _release(self, start: int, end: int) -> None:
        """Let the pages of [start, end) of the mapped file go from this process: read
        through once, a 1.4 GB log would otherwise stay in its resident memory (as
        clean file pages, but counted). They come back from the page cache if read
        again."""
        if not isinstance(self._data, mmap.mmap):
            return
        page = mmap.PAGESIZE
        first = start // page * page
        last = min(end, len(self._data)) // page * page
        if last > first:
            self._data.madvise(mmap.MADV_DONTNEED, first, last - first)

    def _indexed(self) -> Iterator[tuple[Channel, int, bytes]]:
        crc_ok = self._data_section_crc_ok(self._data_end)
        self._check_indexes = not crc_ok
        total = len(self._chunks)
        for number, chunk in enumerate(self._chunks, 1):
            counts = {}
            for channel_id, offset in chunk.message_index_offsets.items():
                counts[channel_id] = self._index_entries(offset)
            chunk = ChunkIndex(
                offset=chunk.offset,
                length=chunk.length,
                start_ns=chunk.start_ns,
                end_ns=chunk.end_ns,
                message_counts={c: n for c, n in counts.items() if n is not None},
                message_index_offsets=chunk.message_index_offsets,
            )
            place = (
                f"chunk {number} of {total} (bytes {chunk.offset}..{chunk.offset + chunk.length})"
            )
            try:
                opcode, length = self._head(chunk.offset, self._data_end)
                if opcode != CHUNK or _RECORD_HEAD.size + length != chunk.length:
                    raise _Malformed("it is not where the chunk index says")
                records = self._chunk_records(chunk.offset, length, chunk)
            except _Malformed as exc:
                self._damaged(place, str(exc), chunk)
                continue
            indexes = yield from self._records(records, place, chunk)
            for channel_id, offset in chunk.message_index_offsets.items():
                if channel_id in indexes:
                    self._compare(
                        offset,
                        indexes[channel_id],
                        f"the message index of {self._topic(channel_id)} after chunk {number}",
                    )
        self._read_metadata()
        self.reached_data_end = True
        if not crc_ok:
            self._compare_channel_copies()
            self._explain_data_section_crc(self._data_end)

    def _read_metadata(self) -> None:
        data = self._data
        for offset, size, name in self._metadata_at:
            try:
                opcode, length = self._head(offset, self._data_end)
                if opcode != METADATA or _RECORD_HEAD.size + length != size:
                    raise _Malformed("it is not where the metadata index says")
                body = _Cursor(data, offset + _RECORD_HEAD.size, offset + size)
                found = body.string()
                if found != name:
                    raise _Malformed(f"it is named {found!r}, its index says {name!r}")
                self.metadata.append((found, body.string_map()))
            except _Malformed as exc:
                self.damage.append(
                    Damage(place=f"metadata record {name!r} (byte {offset})", reason=str(exc))
                )

    def indexed(self) -> bool:
        """Whether the file is whole, so that :meth:`messages_by_channel` reads it
        (summary and data-section CRC present and matching; checked once)."""
        if self._whole is None:
            self._whole = False
            if self.summary_used and self._data_end >= 0:
                at = self._data_end + _RECORD_HEAD.size
                crc = int(_U32.unpack_from(self._data, at)[0])
                self._whole = crc != 0 and self._data_section_crc_ok(self._data_end)
        return self._whole

    def time_range(self) -> tuple[int, int] | None:
        """(first, last) log time of the messages of a whole file, from its chunk
        indexes (None when there are none)."""
        if not self.indexed() or not self._chunks:
            return None
        return min(c.start_ns for c in self._chunks), max(c.end_ns for c in self._chunks)

    def message_count(self) -> int:
        """The messages of a whole file, by its chunk indexes (0 when unknown)."""
        if not self.indexed():
            return 0
        total = 0
        for chunk in self._chunks:
            for offset in chunk.message_index_offsets.values():
                total += self._index_entries(offset) or 0
            self._release_chunk(chunk)
        return total

    def _release_chunk(self, chunk: ChunkIndex) -> None:
        """Let go of a chunk's pages and its message indexes' (a fault maps the pages
        around it too: reading the indexes of a 1.4 GB log kept 945 MB resident)."""
        offsets = list(chunk.message_index_offsets.values())
        around = _FAULT_AROUND
        end = max(offsets, default=chunk.offset + chunk.length) + around
        self._release(max(0, chunk.offset - around), end)

    def messages_by_channel(
        self, window: tuple[int, int] | None = None
    ) -> dict[int, ChannelMessages] | None:
        """Every message, by channel, in file order, found through the message indexes
        with numpy instead of record by record: the fast path of a file that is whole
        (summary and data-section CRC present and matching; every chunk's CRC is
        checked as it is inflated). A chunk whose indexed messages do not account for
        every byte of its records (it holds other records too) is walked record by
        record. None, before anything is read, when the file is not such a file: then
        :meth:`messages` reads it, with everything it checks and reports.

        ``window`` = (start, end): only the messages logged at start <= t < end, from
        only the chunks whose time range meets it (a long log, read a window at a
        time in bounded memory)."""
        if not self.indexed():
            return None

        found: dict[int, list[tuple[Any, Any]]] = {}  # channel → (log times, bodies) per chunk
        damage_before = len(self.damage)
        parts = self._bulk_chunks(found, window)
        if parts is None:
            del self.damage[damage_before:]  # messages() reads the file again, and says it
            return None
        self._read_metadata()
        self.reached_data_end = True
        return {
            channel_id: ChannelMessages.joined(self.channels[channel_id], chunks)
            for channel_id, chunks in found.items()
        }

    def _bulk_chunks(
        self, found: dict[int, list[tuple[Any, Any]]], window: tuple[int, int] | None
    ) -> bool | None:
        import numpy as np

        for number, chunk in enumerate(self._chunks, 1):
            if window is not None and not (
                chunk.start_ns < window[1] and chunk.end_ns >= window[0]
            ):
                continue
            opcode, length = self._head(chunk.offset, self._data_end)
            if opcode != CHUNK or _RECORD_HEAD.size + length != chunk.length:
                return None
            try:
                records = self._chunk_records(chunk.offset, length, chunk)
            except _Malformed:
                return None
            per_chunk = _indexed_messages(self._data, records, chunk, self._data_end)
            if per_chunk is None:  # other records in the chunk: walk it
                walked: dict[int, tuple[list[int], list[bytes]]] = {}
                place = f"chunk {number} of {len(self._chunks)}"
                generator = self._records(records, place, chunk)
                for channel, log_ns, payload in generator:
                    times, bodies = walked.setdefault(channel.id, ([], []))
                    times.append(log_ns)
                    bodies.append(payload)
                if self.damage:
                    return None
                per_chunk = {c: (np.array(t, dtype=np.uint64), b) for c, (t, b) in walked.items()}
            for channel_id, part in per_chunk.items():
                if channel_id not in self.channels:
                    return None
                if window is not None:
                    part = _within(part, window)
                found.setdefault(channel_id, []).append(part)
            self._release_chunk(chunk)
        return True

    def _index_entries(self, offset: int) -> int | None:
        """How many messages one message index record lists (None if it is not one)."""
        try:
            opcode, length = self._head(offset, self._data_end)
            if opcode != MESSAGE_INDEX:
                return None
            body = _Cursor(
                self._data, offset + _RECORD_HEAD.size, offset + _RECORD_HEAD.size + length
            )
            body.u16()
            return body.u32() // 16
        except _Malformed:
            return None

    def _chunk_records(self, at: int, length: int, chunk: ChunkIndex) -> bytes:
        """The uncompressed records of the chunk record at ``at``, checked by its CRC."""
        body = _Cursor(self._data, at + _RECORD_HEAD.size, at + _RECORD_HEAD.size + length)
        start_ns, end_ns, size, crc = body.unpack(_CHUNK_HEAD)
        compression = body.string()
        compressed = body.take(body.u64())
        if body.at != body.end:
            raise _Malformed("its compressed size does not fill the record")
        if self.summary_used and (start_ns, end_ns) != (chunk.start_ns, chunk.end_ns):
            raise _Malformed("its time range differs from its index's")
        records = _inflate(compression, compressed, size)
        compressed.release()
        if crc != 0 and zlib.crc32(records) != crc:
            raise _Malformed("its CRC does not match")
        self._release(at, at + _RECORD_HEAD.size + length)
        return records

    def _damaged(self, place: str, reason: str, chunk: ChunkIndex | None) -> None:
        if chunk is None:
            self.damage.append(Damage(place=place, reason=reason))
            return
        topics = tuple(
            sorted({self.channels[c].topic for c in chunk.message_counts if c in self.channels})
        )
        messages = sum(chunk.message_counts.values()) if chunk.message_counts else None
        self.damage.append(
            Damage(
                place=place,
                reason=reason,
                start_ns=chunk.start_ns,
                end_ns=chunk.end_ns,
                topics=topics,
                messages=messages,
            )
        )

    def _records(
        self,
        records: bytes,
        place: str,
        chunk: ChunkIndex,
    ) -> Generator[tuple[Channel, int, bytes], None, dict[int, bytes]]:
        """The messages of one checked chunk (all parsed before the first is given).
        Returns, when the indexes are being checked, the MessageIndex record each
        channel's messages in it call for, as the writer writes it."""
        out = []
        pairs: dict[int, array[int]] = {}
        at, end = 0, len(records)
        try:
            while at < end:
                if at + _RECORD_HEAD.size > end:
                    raise _Malformed("a record head runs past the chunk's end")
                opcode, length = _RECORD_HEAD.unpack_from(records, at)
                body_at = at + _RECORD_HEAD.size
                at = body_at + length
                if at > end:
                    raise _Malformed("a record runs past the chunk's end")
                if opcode == MESSAGE:
                    channel_id, _, log_ns, _ = _MESSAGE_HEAD.unpack_from(records, body_at)
                    channel = self.channels.get(channel_id)
                    if channel is None:
                        raise _Malformed(
                            f"a message names channel {channel_id}, which the file does not define"
                        )
                    out.append((channel, log_ns, records[body_at + _MESSAGE_HEAD.size : at]))
                    if self._check_indexes:
                        index = pairs.get(channel_id)
                        if index is None:
                            index = pairs[channel_id] = array("Q")
                        index.append(log_ns)
                        index.append(body_at - _RECORD_HEAD.size)
                elif opcode == SCHEMA:
                    schema = _parse_schema(_Cursor(records, body_at, at))
                    self.schemas.setdefault(schema.id, schema)
                elif opcode == CHANNEL:
                    channel = _parse_channel(_Cursor(records, body_at, at))
                    self.channels.setdefault(channel.id, channel)
        except (_Malformed, struct.error) as exc:
            self._damaged(place, f"its records do not parse ({exc})", chunk)
            return {}
        yield from out
        return {
            channel_id: _RECORD_HEAD.pack(MESSAGE_INDEX, rec.MESSAGE_INDEX.size + 8 * len(index))
            + rec.MESSAGE_INDEX.pack(channel_id, 8 * len(index))
            + index.tobytes()
            for channel_id, index in pairs.items()
        }

    def _topic(self, channel_id: int) -> str:
        channel = self.channels.get(channel_id)
        return channel.topic if channel is not None else f"channel {channel_id}"

    def _compare(self, offset: int, record: bytes, what: str) -> None:
        """Note a record that differs from what it must be (rebuilt as ``record``)."""
        if bytes(self._data[offset : offset + len(record)]) != record:
            self._rebuilt.append((offset, record, what))

    def _compare_channel_copies(self) -> None:
        """The schemas and channels the data section repeats, against the summary's."""
        data, at = self._data, len(MAGIC)
        chunks = {c.offset: c.length for c in self._chunks}
        while at < self._data_end:
            if at in chunks:
                at += chunks[at]
                continue
            try:
                opcode, length = self._head(at, self._data_end)
            except _Malformed:
                return  # a damaged record length: what follows is not checked
            if opcode in (SCHEMA, CHANNEL) and length >= 2:
                (record_id,) = _U16.unpack_from(data, at + _RECORD_HEAD.size)
                copy = self._summary_records.get((opcode, record_id))
                if copy is not None and len(copy) == _RECORD_HEAD.size + length:
                    kind = "schema" if opcode == SCHEMA else "channel"
                    self._compare(at, copy, f"the data section's copy of {kind} {record_id}")
            at += _RECORD_HEAD.size + length

    def _explain_data_section_crc(self, data_end: int) -> None:
        """The data section's CRC does not match: if it does with the rebuilt records
        in place of the damaged ones, they were all the damage; else it is elsewhere."""
        stored = int(_U32.unpack_from(self._data, data_end + _RECORD_HEAD.size)[0])
        view, crc, at = memoryview(self._data), 0, 0
        for offset, record, _ in sorted(self._rebuilt):
            crc = zlib.crc32(record, zlib.crc32(view[at:offset], crc))
            at = offset + len(record)
        crc = zlib.crc32(view[at:data_end], crc)
        lost_elsewhere = any(d.lost for d in self.damage)
        # Damaged records that are rebuilt from what they index lose nothing.
        self.damage.extend(
            Damage(
                place=f"{what} (byte {offset})",
                lost=False,
                reason="it does not match what it describes",
            )
            for offset, record, what in self._rebuilt
        )
        if crc != stored and not lost_elsewhere:
            self.damage.append(
                Damage(
                    place=f"the data section (bytes 0..{data_end})",
                    reason="its CRC does not match, though every chunk's does: a record "
                    "outside the chunks that nothing else can check (a parameter or run "
                    "record, the header) is damaged",
                )
            )

    def _scanned(self) -> Iterator[tuple[Channel, int, bytes]]:
        """Front to back through the data section, for a file without a usable summary."""
        data = self._data
        full = self._has_footer()
        end = len(data)
        at = len(MAGIC)
        number = 0
        last_end_ns: int | None = None
        while at < end:
            try:
                opcode, length = self._head(at, end)
            except _Malformed as exc:
                if full:
                    self.damage.append(
                        Damage(
                            place=f"the data section from byte {at}",
                            start_ns=last_end_ns,
                            end_ns=None,
                            reason=f"{exc}: nothing after it can be read",
                        )
                    )
                else:
                    self.problem = "the file ends early (a record is cut off)"
                return
            body_at = at + _RECORD_HEAD.size
            next_at = body_at + length
            body = _Cursor(data, body_at, next_at)
            try:
                if opcode == CHUNK:
                    number += 1
                    counts, after = self._following_indexes(next_at, end)
                    start_ns, end_ns = (
                        _CHUNK_HEAD.unpack_from(data, body_at)[:2]
                        if (length >= _CHUNK_HEAD.size)
                        else (None, None)
                    )
                    chunk = ChunkIndex(
                        offset=at,
                        length=next_at - at,
                        start_ns=start_ns or 0,
                        end_ns=end_ns or 0,
                        message_counts=counts,
                    )
                    place = f"chunk {number} (bytes {at}..{next_at})"
                    try:
                        records = self._chunk_records(at, length, chunk)
                    except _Malformed as exc:
                        self._damaged(place, str(exc), chunk)
                    else:
                        last_end_ns = end_ns
                        yield from self._records(records, place, chunk)
                    at = after
                    continue
                if opcode == MESSAGE:
                    channel_id, _, log_ns, _ = body.unpack(_MESSAGE_HEAD)
                    channel = self.channels.get(channel_id)
                    if channel is None:
                        raise _Malformed(
                            f"a message names channel {channel_id}, which the file does not define"
                        )
                    yield channel, log_ns, bytes(data[body.at : next_at])
                elif opcode == SCHEMA:
                    schema = _parse_schema(body)
                    self.schemas.setdefault(schema.id, schema)
                elif opcode == CHANNEL:
                    channel = _parse_channel(body)
                    self.channels.setdefault(channel.id, channel)
                elif opcode == METADATA:
                    name = body.string()
                    self.metadata.append((name, body.string_map()))
                elif opcode == DATA_END:
                    self.reached_data_end = True
                    if not self._data_section_crc_ok(at):
                        self._explain_data_section_crc(at)
                    break
                elif opcode == FOOTER:
                    break
            except _Malformed as exc:
                self.damage.append(
                    Damage(place=f"the record at byte {at} (opcode {opcode:#04x})", reason=str(exc))
                )
            at = next_at
        if not self.reached_data_end:
            if full:
                self.damage.append(
                    Damage(place="the data section", reason="it has no DataEnd record")
                )
            elif not self.problem:
                self.problem = "the file has no footer"

    def _following_indexes(self, at: int, end: int) -> tuple[dict[int, int], int]:
        """The message counts per channel of the MessageIndex records at ``at`` (those
        that follow a chunk), and where the records after them begin."""
        counts: dict[int, int] = {}
        data = self._data
        while at + _RECORD_HEAD.size <= end:
            opcode, length = _RECORD_HEAD.unpack_from(data, at)
            if (
                opcode != MESSAGE_INDEX
                or at + _RECORD_HEAD.size + length > end
                or length < rec.MESSAGE_INDEX.size
            ):
                break
            channel_id, size = rec.MESSAGE_INDEX.unpack_from(data, at + _RECORD_HEAD.size)
            counts[channel_id] = size // 16
            at += _RECORD_HEAD.size + length
        return counts, at

    @property
    def summary_problem(self) -> str:
        """Why the summary was not used ("" when it was, or when there is none)."""
        return self._summary_problem


@dataclass
class ChannelMessages:
    """A channel's messages: their log times and serialized bodies, either one row
    each of a (count, size) uint8 array (when all have one size) or a list of bytes."""

    channel: Channel
    log_ns: Any
    """numpy uint64, one per message."""
    rows: Any = None
    """numpy uint8 (count, size), when every message has that size."""
    bodies: list[bytes] | None = None

    def __len__(self) -> int:
        return len(self.log_ns)

    def as_bytes(self) -> list[bytes]:
        if self.bodies is None:
            self.bodies = [row.tobytes() for row in self.rows]
        return self.bodies

    @staticmethod
    def joined(channel: Channel, parts: list[tuple[Any, Any]]) -> ChannelMessages:
        import numpy as np

        log_ns = np.concatenate([t for t, _ in parts]) if parts else np.zeros(0, np.uint64)
        arrays = [b for _, b in parts if not isinstance(b, list)]
        if len(arrays) == len(parts) and len({a.shape[1] for a in arrays}) == 1:
            return ChannelMessages(channel, log_ns, rows=np.concatenate(arrays))
        bodies: list[bytes] = []
        for _, b in parts:
            bodies += b if isinstance(b, list) else [row.tobytes() for row in b]
        return ChannelMessages(channel, log_ns, bodies=bodies)


_MESSAGE_BODY_HEAD = rec.MESSAGE.size  # channel id, sequence, log time, publish time


def _indexed_messages(
    data: bytes | mmap.mmap, records: bytes, chunk: ChunkIndex, data_end: int
) -> dict[int, tuple[Any, Any]] | None:
    """The messages of one inflated chunk by channel, located by its message indexes
    and checked against the records they point at (a message record, of that
    channel, at that time); None when they do not account for every byte of the
    chunk's records, or do not check."""
    import numpy as np

    buf = np.frombuffer(records, dtype=np.uint8)
    out: dict[int, tuple[Any, Any]] = {}
    covered = 0
    head = _RECORD_HEAD.size
    for channel_id, offset in chunk.message_index_offsets.items():
        if offset + head + 6 > data_end:
            return None
        opcode, length = _RECORD_HEAD.unpack_from(data, offset)
        index_channel, size = rec.MESSAGE_INDEX.unpack_from(data, offset + head)
        if opcode != MESSAGE_INDEX or index_channel != channel_id:
            return None
        if size % rec.MESSAGE_INDEX_ENTRY.size or rec.MESSAGE_INDEX.size + size != length:
            return None
        entries = np.frombuffer(data, dtype="<u8", count=size // 8, offset=offset + head + 6)
        entries = entries.reshape(-1, 2)
        at = entries[:, 1].astype(np.int64)
        order = np.argsort(at, kind="stable")  # file order, whatever the index's order
        at, log_ns = at[order], entries[order, 0]
        if at.size == 0:
            continue
        if at.min() < 0 or at.max() + head + _MESSAGE_BODY_HEAD > buf.size:
            return None
        # Each record's opcode, length, channel, sequence and log time, in one gather.
        heads = _gather(buf, at, head + 14)
        if not (heads[:, 0] == MESSAGE).all():
            return None
        lengths = heads[:, 1:9].copy().view("<u8")[:, 0].astype(np.int64)
        if (lengths < _MESSAGE_BODY_HEAD).any() or (at + head + lengths > buf.size).any():
            return None
        channels = heads[:, head : head + 2].copy().view("<u2")[:, 0]
        times = heads[:, head + 6 : head + 14].copy().view("<u8")[:, 0]
        if not ((channels == channel_id).all() and (times == log_ns).all()):
            return None
        covered += int((head + lengths).sum())
        starts = at + head + _MESSAGE_BODY_HEAD
        sizes = lengths - _MESSAGE_BODY_HEAD
        if (sizes == sizes[0]).all():
            out[channel_id] = (log_ns.copy(), _gather(buf, starts, int(sizes[0])))
        else:
            out[channel_id] = (
                log_ns.copy(),
                [records[a : a + n] for a, n in zip(starts.tolist(), sizes.tolist())],
            )
    if covered != len(records):
        return None
    return out


def _within(part: tuple[Any, Any], window: tuple[int, int]) -> tuple[Any, Any]:
    """The messages of one chunk's channel logged in [start, end)."""
    log_ns, bodies = part
    keep = (log_ns >= window[0]) & (log_ns < window[1])
    if keep.all():
        return part
    if isinstance(bodies, list):
        return log_ns[keep], [b for b, k in zip(bodies, keep.tolist()) if k]
    return log_ns[keep], bodies[keep]


def _gather(buf: Any, starts: Any, width: int) -> Any:
    """buf[start : start + width] for each start, as a (count, width) array."""
    import numpy as np

    if width <= 16:
        # A field: an index per byte is cheapest (measured: 50-75 us for 1000 rows,
        # against 160 us for a window view, whose set-up is the cost).
        return buf[starts[:, None] + np.arange(width)]
    # A message body: a row per start of a strided view, one copy of whole rows, not
    # an index per byte (54 us for 1000 rows of 200 bytes, against 940 us).
    rows = np.lib.stride_tricks.as_strided(
        buf, shape=(buf.size - width + 1, width), strides=(1, 1), writeable=False
    )
    return rows[starts]

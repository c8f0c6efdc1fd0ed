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
from pathlib import Path
from typing import Any

from ..errors import LogError
from . import mcap_records as rec
from .mcap_bulk import ChannelMessages, bulk_chunks
from .mcap_parse import (
    Channel,
    ChunkIndex,
    Cursor,
    Damage,
    Malformed,
    Schema,
    inflate,
    parse_channel,
    parse_chunk_index,
    parse_schema,
)
from .mcap_records import MAGIC, Opcode
from .mcap_scan import compare, compare_channel_copies, explain_data_section_crc, scanned

CHANNEL, CHUNK, CHUNK_INDEX = Opcode.CHANNEL, Opcode.CHUNK, Opcode.CHUNK_INDEX
DATA_END, FOOTER, MESSAGE, METADATA = (
    Opcode.DATA_END,
    Opcode.FOOTER,
    Opcode.MESSAGE,
    Opcode.METADATA,
)
MESSAGE_INDEX, METADATA_INDEX, SCHEMA = Opcode.MESSAGE_INDEX, Opcode.METADATA_INDEX, Opcode.SCHEMA

_RECORD_HEAD = rec.RECORD_HEAD
_U16, _U32 = rec.U16, rec.U32
_CHUNK_HEAD, _MESSAGE_HEAD = rec.CHUNK, rec.MESSAGE
_FAULT_AROUND = 64 << 10
"""A fault in a file mapping maps this much around it (Linux's fault_around_bytes)."""
_RELEASE_BLOCK = 64 << 20
"""The data section's CRC is computed over blocks of this size, each let go after."""
_FOOTER = rec.FOOTER_RECORD
_DATA_END_SIZE = _RECORD_HEAD.size + rec.DATA_END.size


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
        except Malformed as exc:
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
            body = Cursor(data, at + _RECORD_HEAD.size, at + _RECORD_HEAD.size + length)
            if opcode == SCHEMA:
                schema = parse_schema(body)
                self.schemas[schema.id] = schema
                self._summary_records[SCHEMA, schema.id] = bytes(data[at : body.end])
            elif opcode == CHANNEL:
                channel = parse_channel(body)
                self.channels[channel.id] = channel
                self._summary_records[CHANNEL, channel.id] = bytes(data[at : body.end])
            elif opcode == CHUNK_INDEX:
                self._chunks.append(parse_chunk_index(body))
            elif opcode == METADATA_INDEX:
                offset, size = body.u64(), body.u64()
                self._metadata_at.append((offset, size, body.string()))
            at = body.end
        self._chunks.sort(key=lambda c: c.offset)

    def _head(self, at: int, end: int) -> tuple[int, int]:
        if at + _RECORD_HEAD.size > end:
            raise Malformed(f"a record head at byte {at} runs past the end")
        opcode, length = _RECORD_HEAD.unpack_from(self._data, at)
        if at + _RECORD_HEAD.size + length > end:
            raise Malformed(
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
            yield from scanned(self)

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
                    raise Malformed("it is not where the chunk index says")
                records = self._chunk_records(chunk.offset, length, chunk)
            except Malformed as exc:
                self._damaged(place, str(exc), chunk)
                continue
            indexes = yield from self._records(records, place, chunk)
            for channel_id, offset in chunk.message_index_offsets.items():
                if channel_id in indexes:
                    compare(
                        self,
                        offset,
                        indexes[channel_id],
                        f"the message index of {self._topic(channel_id)} after chunk {number}",
                    )
        self._read_metadata()
        self.reached_data_end = True
        if not crc_ok:
            compare_channel_copies(self)
            explain_data_section_crc(self, self._data_end)

    def _read_metadata(self) -> None:
        data = self._data
        for offset, size, name in self._metadata_at:
            try:
                opcode, length = self._head(offset, self._data_end)
                if opcode != METADATA or _RECORD_HEAD.size + length != size:
                    raise Malformed("it is not where the metadata index says")
                body = Cursor(data, offset + _RECORD_HEAD.size, offset + size)
                found = body.string()
                if found != name:
                    raise Malformed(f"it is named {found!r}, its index says {name!r}")
                self.metadata.append((found, body.string_map()))
            except Malformed as exc:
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
        parts = bulk_chunks(self, found, window)
        if parts is None:
            del self.damage[damage_before:]  # messages() reads the file again, and says it
            return None
        self._read_metadata()
        self.reached_data_end = True
        return {
            channel_id: ChannelMessages.joined(self.channels[channel_id], chunks)
            for channel_id, chunks in found.items()
        }

    def _index_entries(self, offset: int) -> int | None:
        """How many messages one message index record lists (None if it is not one)."""
        try:
            opcode, length = self._head(offset, self._data_end)
            if opcode != MESSAGE_INDEX:
                return None
            body = Cursor(
                self._data, offset + _RECORD_HEAD.size, offset + _RECORD_HEAD.size + length
            )
            body.u16()
            return body.u32() // 16
        except Malformed:
            return None

    def _chunk_records(self, at: int, length: int, chunk: ChunkIndex) -> bytes:
        """The uncompressed records of the chunk record at ``at``, checked by its CRC."""
        body = Cursor(self._data, at + _RECORD_HEAD.size, at + _RECORD_HEAD.size + length)
        start_ns, end_ns, size, crc = body.unpack(_CHUNK_HEAD)
        compression = body.string()
        compressed = body.take(body.u64())
        if body.at != body.end:
            raise Malformed("its compressed size does not fill the record")
        if self.summary_used and (start_ns, end_ns) != (chunk.start_ns, chunk.end_ns):
            raise Malformed("its time range differs from its index's")
        records = inflate(compression, compressed, size)
        compressed.release()
        if crc != 0 and zlib.crc32(records) != crc:
            raise Malformed("its CRC does not match")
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
                    raise Malformed("a record head runs past the chunk's end")
                opcode, length = _RECORD_HEAD.unpack_from(records, at)
                body_at = at + _RECORD_HEAD.size
                at = body_at + length
                if at > end:
                    raise Malformed("a record runs past the chunk's end")
                if opcode == MESSAGE:
                    channel_id, _, log_ns, _ = _MESSAGE_HEAD.unpack_from(records, body_at)
                    channel = self.channels.get(channel_id)
                    if channel is None:
                        raise Malformed(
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
                    schema = parse_schema(Cursor(records, body_at, at))
                    self.schemas.setdefault(schema.id, schema)
                elif opcode == CHANNEL:
                    channel = parse_channel(Cursor(records, body_at, at))
                    self.channels.setdefault(channel.id, channel)
        except (Malformed, struct.error) as exc:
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

    @property
    def summary_problem(self) -> str:
        """Why the summary was not used ("" when it was, or when there is none)."""
        return self._summary_problem

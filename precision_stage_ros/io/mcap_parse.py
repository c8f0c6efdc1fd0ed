"""The records of an MCAP file parsed, every field bounds-checked (ROS-free): the
schemas, channels and chunk indexes, the chunks inflated, and what is damaged, named
(:class:`Damage`). :mod:`.mcap_reader` reads a file with them."""

from __future__ import annotations

import mmap
import struct
from dataclasses import dataclass, field

from . import mcap_records as rec

# The largest chunk this reader inflates: a damaged size field must not ask for more.
MAX_CHUNK_BYTES = 1 << 31


class Malformed(Exception):
    """A record that does not parse (an internal signal, turned into Damage or LogError)."""


class Cursor:
    """Little-endian fields of one record body, in order, with bounds checked."""

    def __init__(self, data: bytes | mmap.mmap, start: int = 0, end: int | None = None):
        self.data = data
        self.at = start
        self.end = len(data) if end is None else end

    def take(self, size: int) -> memoryview:
        if size < 0 or self.at + size > self.end:
            raise Malformed(f"a field of {size} bytes runs past its record")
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
            raise Malformed("a string is not UTF-8") from None

    def blob(self) -> bytes:
        return bytes(self.take(self.u32()))

    def string_map(self) -> dict[str, str]:
        size = self.u32()
        body = Cursor(self.data, self.at, self.at + size)
        if body.end > self.end:
            raise Malformed("a map runs past its record")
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


def parse_schema(body: Cursor) -> Schema:
    return Schema(id=body.u16(), name=body.string(), encoding=body.string(), data=body.blob())


def parse_channel(body: Cursor) -> Channel:
    return Channel(
        id=body.u16(),
        schema_id=body.u16(),
        topic=body.string(),
        message_encoding=body.string(),
        metadata=body.string_map(),
    )


def parse_chunk_index(body: Cursor) -> ChunkIndex:
    start_ns, end_ns, offset, length = body.unpack(_CHUNK_INDEX_HEAD)
    size = body.u32()
    if body.at + size > body.end:
        raise Malformed("a map runs past its record")
    offsets = Cursor(body.data, body.at, body.at + size)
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


def inflate(compression: str, data: memoryview, size: int) -> bytes:
    if size > MAX_CHUNK_BYTES:
        raise Malformed(f"its uncompressed size ({size} bytes) is beyond any chunk")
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
            raise Malformed(f"unknown chunk compression {compression!r}")
    except Malformed:
        raise
    except Exception as exc:  # zstd and lz4 raise errors of their own kinds
        raise Malformed(f"it does not decompress ({exc})") from None
    if len(out) != size:
        raise Malformed(f"it decompresses to {len(out)} bytes, not the {size} it declares")
    return out

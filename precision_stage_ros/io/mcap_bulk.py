"""A channel's messages located in bulk through the chunks' message indexes, with
numpy, each checked against the record it points at (:meth:`.mcap_reader.McapReader.
messages_by_channel`)."""

from __future__ import annotations

import mmap
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from . import mcap_records as rec
from .mcap_parse import Channel, ChunkIndex, Malformed
from .mcap_records import Opcode

if TYPE_CHECKING:
    from .mcap_reader import McapReader

_RECORD_HEAD = rec.RECORD_HEAD
CHUNK, MESSAGE, MESSAGE_INDEX = Opcode.CHUNK, Opcode.MESSAGE, Opcode.MESSAGE_INDEX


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


def indexed_messages(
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


def within(part: tuple[Any, Any], window: tuple[int, int]) -> tuple[Any, Any]:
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


def bulk_chunks(
    reader: McapReader, found: dict[int, list[tuple[Any, Any]]], window: tuple[int, int] | None
) -> bool | None:
    """Each chunk (meeting ``window``) into ``found``, by channel, through its message
    indexes; a chunk with other records in it is walked. None when the file is not one
    this path reads (then :meth:`McapReader.messages` reads it)."""
    import numpy as np

    for number, chunk in enumerate(reader._chunks, 1):
        if window is not None and not (chunk.start_ns < window[1] and chunk.end_ns >= window[0]):
            continue
        opcode, length = reader._head(chunk.offset, reader._data_end)
        if opcode != CHUNK or _RECORD_HEAD.size + length != chunk.length:
            return None
        try:
            records = reader._chunk_records(chunk.offset, length, chunk)
        except Malformed:
            return None
        per_chunk = indexed_messages(reader._data, records, chunk, reader._data_end)
        if per_chunk is None:  # other records in the chunk: walk it
            walked: dict[int, tuple[list[int], list[bytes]]] = {}
            place = f"chunk {number} of {len(reader._chunks)}"
            generator = reader._records(records, place, chunk)
            for channel, log_ns, payload in generator:
                times, bodies = walked.setdefault(channel.id, ([], []))
                times.append(log_ns)
                bodies.append(payload)
            if reader.damage:
                return None
            per_chunk = {c: (np.array(t, dtype=np.uint64), b) for c, (t, b) in walked.items()}
        for channel_id, part in per_chunk.items():
            if channel_id not in reader.channels:
                return None
            if window is not None:
                part = within(part, window)
            found.setdefault(channel_id, []).append(part)
        reader._release_chunk(chunk)
    return True

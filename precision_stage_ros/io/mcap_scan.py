"""The parts of reading an MCAP file that only damage needs (ROS-free): the walk front to
back through a data section without a usable summary, and the explanation of a data
section whose CRC fails (which records were rebuilt, what is lost). Functions of a
:class:`.mcap_reader.McapReader`, which calls them."""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from typing import TYPE_CHECKING

from . import mcap_records as rec
from .mcap_parse import Channel, ChunkIndex, Cursor, Damage, Malformed, parse_channel, parse_schema
from .mcap_records import MAGIC, Opcode

if TYPE_CHECKING:
    from .mcap_reader import McapReader

CHANNEL, CHUNK, DATA_END, FOOTER = Opcode.CHANNEL, Opcode.CHUNK, Opcode.DATA_END, Opcode.FOOTER
MESSAGE, MESSAGE_INDEX, METADATA, SCHEMA = (
    Opcode.MESSAGE,
    Opcode.MESSAGE_INDEX,
    Opcode.METADATA,
    Opcode.SCHEMA,
)
_RECORD_HEAD = rec.RECORD_HEAD
_U16, _U32 = rec.U16, rec.U32
_CHUNK_HEAD, _MESSAGE_HEAD = rec.CHUNK, rec.MESSAGE


def compare(reader: McapReader, offset: int, record: bytes, what: str) -> None:
    """Note a record that differs from what it must be (rebuilt as ``record``)."""
    if bytes(reader._data[offset : offset + len(record)]) != record:
        reader._rebuilt.append((offset, record, what))


def compare_channel_copies(reader: McapReader) -> None:
    """The schemas and channels the data section repeats, against the summary's."""
    data, at = reader._data, len(MAGIC)
    chunks = {c.offset: c.length for c in reader._chunks}
    while at < reader._data_end:
        if at in chunks:
            at += chunks[at]
            continue
        try:
            opcode, length = reader._head(at, reader._data_end)
        except Malformed:
            return  # a damaged record length: what follows is not checked
        if opcode in (SCHEMA, CHANNEL) and length >= 2:
            (record_id,) = _U16.unpack_from(data, at + _RECORD_HEAD.size)
            copy = reader._summary_records.get((opcode, record_id))
            if copy is not None and len(copy) == _RECORD_HEAD.size + length:
                kind = "schema" if opcode == SCHEMA else "channel"
                compare(reader, at, copy, f"the data section's copy of {kind} {record_id}")
        at += _RECORD_HEAD.size + length


def explain_data_section_crc(reader: McapReader, data_end: int) -> None:
    """The data section's CRC does not match: if it does with the rebuilt records
    in place of the damaged ones, they were all the damage; else it is elsewhere."""
    stored = int(_U32.unpack_from(reader._data, data_end + _RECORD_HEAD.size)[0])
    view, crc, at = memoryview(reader._data), 0, 0
    for offset, record, _ in sorted(reader._rebuilt):
        crc = zlib.crc32(record, zlib.crc32(view[at:offset], crc))
        at = offset + len(record)
    crc = zlib.crc32(view[at:data_end], crc)
    lost_elsewhere = any(d.lost for d in reader.damage)
    # Damaged records that are rebuilt from what they index lose nothing.
    reader.damage.extend(
        Damage(
            place=f"{what} (byte {offset})",
            lost=False,
            reason="it does not match what it describes",
        )
        for offset, record, what in reader._rebuilt
    )
    if crc != stored and not lost_elsewhere:
        reader.damage.append(
            Damage(
                place=f"the data section (bytes 0..{data_end})",
                reason="its CRC does not match, though every chunk's does: a record "
                "outside the chunks that nothing else can check (a parameter or run "
                "record, the header) is damaged",
            )
        )


def scanned(reader: McapReader) -> Iterator[tuple[Channel, int, bytes]]:
    """Front to back through the data section, for a file without a usable summary."""
    data = reader._data
    full = reader._has_footer()
    end = len(data)
    at = len(MAGIC)
    number = 0
    last_end_ns: int | None = None
    while at < end:
        try:
            opcode, length = reader._head(at, end)
        except Malformed as exc:
            if full:
                reader.damage.append(
                    Damage(
                        place=f"the data section from byte {at}",
                        start_ns=last_end_ns,
                        end_ns=None,
                        reason=f"{exc}: nothing after it can be read",
                    )
                )
            else:
                reader.problem = "the file ends early (a record is cut off)"
            return
        body_at = at + _RECORD_HEAD.size
        next_at = body_at + length
        body = Cursor(data, body_at, next_at)
        try:
            if opcode == CHUNK:
                number += 1
                counts, after = following_indexes(reader, next_at, end)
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
                    records = reader._chunk_records(at, length, chunk)
                except Malformed as exc:
                    reader._damaged(place, str(exc), chunk)
                else:
                    last_end_ns = end_ns
                    yield from reader._records(records, place, chunk)
                at = after
                continue
            if opcode == MESSAGE:
                channel_id, _, log_ns, _ = body.unpack(_MESSAGE_HEAD)
                channel = reader.channels.get(channel_id)
                if channel is None:
                    raise Malformed(
                        f"a message names channel {channel_id}, which the file does not define"
                    )
                yield channel, log_ns, bytes(data[body.at : next_at])
            elif opcode == SCHEMA:
                schema = parse_schema(body)
                reader.schemas.setdefault(schema.id, schema)
            elif opcode == CHANNEL:
                channel = parse_channel(body)
                reader.channels.setdefault(channel.id, channel)
            elif opcode == METADATA:
                name = body.string()
                reader.metadata.append((name, body.string_map()))
            elif opcode == DATA_END:
                reader.reached_data_end = True
                if not reader._data_section_crc_ok(at):
                    explain_data_section_crc(reader, at)
                break
            elif opcode == FOOTER:
                break
        except Malformed as exc:
            reader.damage.append(
                Damage(place=f"the record at byte {at} (opcode {opcode:#04x})", reason=str(exc))
            )
        at = next_at
    if not reader.reached_data_end:
        if full:
            reader.damage.append(
                Damage(place="the data section", reason="it has no DataEnd record")
            )
        elif not reader.problem:
            reader.problem = "the file has no footer"


def following_indexes(reader: McapReader, at: int, end: int) -> tuple[dict[int, int], int]:
    """The message counts per channel of the MessageIndex records at ``at`` (those
    that follow a chunk), and where the records after them begin."""
    counts: dict[int, int] = {}
    data = reader._data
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

"""The MCAP format's records, named once for the writer and the reader (ROS-free).

Each record is an opcode (one byte), the length of its body (u64) and the body. A body
starts with fixed-size fields, named here as :class:`Fields` (little-endian), and goes
on with variable parts in the order each record's comment gives: a string is a u32
length and UTF-8 bytes, a map a u32 byte length and its entries, bytes a u32 (u64 for
a chunk's records) length and the bytes. As foxglove's ``mcap/records.py`` names them;
the specification is https://mcap.dev/spec.
"""

from __future__ import annotations

import enum
import struct

MAGIC = b"\x89MCAP0\r\n"
"""At the start of the file and after its footer."""


class Opcode(enum.IntEnum):
    HEADER = 0x01
    FOOTER = 0x02
    SCHEMA = 0x03
    CHANNEL = 0x04
    MESSAGE = 0x05
    CHUNK = 0x06
    MESSAGE_INDEX = 0x07
    CHUNK_INDEX = 0x08
    ATTACHMENT = 0x09
    ATTACHMENT_INDEX = 0x0A
    STATISTICS = 0x0B
    METADATA = 0x0C
    METADATA_INDEX = 0x0D
    SUMMARY_OFFSET = 0x0E
    DATA_END = 0x0F


class Fields(struct.Struct):
    """Fixed-size little-endian fields, each named: ``Fields("id:H schema_id:H")``."""

    def __init__(self, spec: str):
        pairs = [field.split(":") for field in spec.split()]
        super().__init__("<" + "".join(code for _name, code in pairs))
        self.names = tuple(name for name, _code in pairs)


RECORD_HEAD = Fields("opcode:B length:Q")
"""Every record's first nine bytes: its opcode and the length of its body."""

# Header: profile (string), library (string).
SCHEMA = Fields("id:H")
"""Then name (string), encoding (string), data (bytes, u32 length)."""
CHANNEL = Fields("id:H schema_id:H")
"""Then topic (string), message_encoding (string), metadata (map of strings)."""
MESSAGE = Fields("channel_id:H sequence:I log_time:Q publish_time:Q")
"""Then the data, to the end of the record."""
MESSAGE_RECORD = Fields("opcode:B length:Q channel_id:H sequence:I log_time:Q publish_time:Q")
"""A message record's head and fixed fields in one: the writer's per-message pack."""
CHUNK = Fields("message_start_time:Q message_end_time:Q uncompressed_size:Q uncompressed_crc:I")
"""Then compression (string), records (bytes, u64 length)."""
MESSAGE_INDEX = Fields("channel_id:H entries_length:I")
"""Then entries_length bytes of MESSAGE_INDEX_ENTRY."""
MESSAGE_INDEX_ENTRY = Fields("log_time:Q offset:Q")
"""A message's log time and its offset in the chunk's uncompressed records."""
CHUNK_INDEX = Fields("message_start_time:Q message_end_time:Q chunk_start_offset:Q chunk_length:Q")
"""Then message_index_offsets (map of CHANNEL_OFFSET, u32 byte length),
message_index_length (u64), compression (string), and CHUNK_SIZES."""
CHANNEL_OFFSET = Fields("channel_id:H offset:Q")
"""An entry of a chunk index's message index offsets."""
CHUNK_SIZES = Fields("compressed_size:Q uncompressed_size:Q")
"""A chunk index's last fields."""
STATISTICS = Fields(
    "message_count:Q schema_count:H channel_count:I attachment_count:I metadata_count:I "
    "chunk_count:I message_start_time:Q message_end_time:Q"
)
"""Then channel_message_counts (map of CHANNEL_COUNT, u32 byte length)."""
CHANNEL_COUNT = Fields("channel_id:H message_count:Q")
# Metadata: name (string), metadata (map of strings).
METADATA_INDEX = Fields("offset:Q length:Q")
"""Then name (string)."""
SUMMARY_OFFSET = Fields("group_opcode:B group_start:Q group_length:Q")
DATA_END = Fields("data_section_crc:I")
FOOTER = Fields("summary_start:Q summary_offset_start:Q summary_crc:I")
FOOTER_RECORD = Fields("opcode:B length:Q summary_start:Q summary_offset_start:Q summary_crc:I")
"""The footer whole, head included: the fixed-size record before the closing magic."""

U16, U32, U64 = Fields("value:H"), Fields("value:I"), Fields("value:Q")
"""The length prefixes and plain integers of the variable parts."""

"""Just enough CDR to read this package's messages fast, without ROS.

Logs hold tens of thousands of sensor_msgs/JointState; a generic dynamic
decoder spends most of the analysis time on them. Their layout is fixed, so
they are read here with ``struct`` directly. Alignment in CDR is relative to
the payload, which starts after the 4-byte encapsulation header.
"""

from __future__ import annotations

import struct
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from ..errors import LogError

_HEADER = 4
make_record = tuple.__new__
"""``make_record(Record, (field, ...))``: a NamedTuple record from all its fields in
order, without the class's ``__new__``, which is Python: per sample, 0.25 µs against
0.56 µs for ``ControllerTimingRecord(k, compute_us, write_us)``, measured here. Nothing
checks the count but the encoder (a vector of another length is refused), so the loops
use it only where every field is written out."""
# The encapsulation header every message this package writes starts with (CDR, little-endian).
CDR_LE_HEADER = b"\x00\x01\x00\x00"


class JointStateRecord(NamedTuple):
    stamp_ns: int
    name: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


def _endian(buf: bytes) -> str:
    if len(buf) < _HEADER:
        raise LogError("CDR message shorter than its encapsulation header")
    if buf[1] == 1:
        return "<"
    if buf[1] == 0:
        return ">"
    raise LogError(f"unsupported CDR encapsulation {buf[:2].hex()}")


_STAMP_LE = struct.Struct("<iI")


def stamp_ns(buf: bytes) -> int:
    """The builtin_interfaces/Time that opens a message (Header.stamp, Clock.clock …)."""
    if len(buf) >= _HEADER + 8 and buf[1] == 1:  # little-endian, as every node writes
        sec, nanosec = _STAMP_LE.unpack_from(buf, _HEADER)
        return int(sec * 1_000_000_000 + nanosec)
    try:
        sec, nanosec = struct.unpack_from(_endian(buf) + "iI", buf, _HEADER)
    except struct.error:
        raise LogError(f"a {len(buf)}-byte message is too short for its stamp") from None
    return int(sec) * 1_000_000_000 + int(nanosec)


def _align(offset: int, size: int) -> int:
    rel = offset - _HEADER
    return _HEADER + (rel + size - 1) // size * size


def decode_joint_state(buf: bytes, *, with_names: bool = True) -> JointStateRecord:
    try:
        e = _endian(buf)
        sec, nanosec, frame_len = struct.unpack_from(e + "iII", buf, _HEADER)
        offset = _HEADER + 12 + frame_len
        offset = _align(offset, 4)
        (count,) = struct.unpack_from(e + "I", buf, offset)
        offset += 4
        names: list[str] = []
        for _ in range(count):
            offset = _align(offset, 4)
            (length,) = struct.unpack_from(e + "I", buf, offset)
            offset += 4
            if with_names:
                names.append(buf[offset : offset + length - 1].decode("utf-8"))
            offset += length
        arrays = []
        for _ in range(3):
            offset = _align(offset, 4)
            (count,) = struct.unpack_from(e + "I", buf, offset)
            offset += 4
            if count:
                offset = _align(offset, 8)
                arrays.append(struct.unpack_from(f"{e}{count}d", buf, offset))
                offset += 8 * count
            else:
                arrays.append(())
    except (struct.error, UnicodeDecodeError) as exc:
        raise LogError(f"truncated or malformed JointState message: {exc}") from None
    return JointStateRecord(sec * 1_000_000_000 + nanosec, tuple(names), *arrays)


def joint_state_layout(buf: bytes) -> list[tuple[int, int]] | None:
    """(offset, count) of position, velocity and effort in a little-endian JointState."""
    if len(buf) < _HEADER or buf[1] != 1:
        return None
    (frame_len,) = struct.unpack_from("<I", buf, _HEADER + 8)
    offset = _align(_HEADER + 12 + frame_len, 4)
    (count,) = struct.unpack_from("<I", buf, offset)
    offset += 4
    for _ in range(count):
        offset = _align(offset, 4)
        (length,) = struct.unpack_from("<I", buf, offset)
        offset += 4 + length
    layout = []
    for _ in range(3):
        offset = _align(offset, 4)
        (count,) = struct.unpack_from("<I", buf, offset)
        offset += 4
        if count:
            offset = _align(offset, 8)
        layout.append((offset, count))
        offset += 8 * count
    return layout


def _stamp_bytes(stamps_ns: npt.ArrayLike) -> npt.NDArray[np.uint8]:
    """builtin_interfaces/Time of each stamp (sec int32, nanosec uint32, little-endian),
    as the rows of an (n, 8) byte array, as ``struct``'s ``<iI`` packs ``divmod``'s."""
    stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    sec, nanosec = np.divmod(stamps, 1_000_000_000)
    if len(stamps) and (sec.min() < -(2**31) or sec.max() >= 2**31):
        raise ValueError("a stamp's seconds do not fit builtin_interfaces/Time's int32")
    out = np.empty((len(stamps), 8), dtype=np.uint8)
    out[:, :4] = sec.astype("<i4").view(np.uint8).reshape(-1, 4)
    out[:, 4:] = nanosec.astype("<u4").view(np.uint8).reshape(-1, 4)
    return out


class JointStateEncoder:
    """Serialize and read JointStates of one fixed shape (names, array lengths) fast.

    The loop sends the same shape every sample: every byte of such a message but the
    stamp and the numbers is the same (the header, frame id, names, counts and
    padding). So the message is laid out once, as constant runs between the variable
    fields, and one precompiled ``struct`` writes it (the runs as ``s`` fields) or
    reads it (the runs skipped, and compared).
    """

    __slots__ = (
        "name",
        "lengths",
        "size",
        "_pack",
        "_unpack",
        "_constants",
        "_checks",
        "_slices",
        "_template",
        "_arrays",
    )

    def __init__(
        self,
        *,
        name: tuple[str, ...] | list[str],
        positions: int,
        velocities: int = 0,
        efforts: int = 0,
        frame_id: str = "",
    ):
        self.name = tuple(name)
        self.lengths = (positions, velocities, efforts)
        # The whole message, laid out field by field (CDR alignment is relative to
        # the payload, after the 4-byte encapsulation header).
        fmt = ["<4siI"]  # encapsulation, stamp.sec, stamp.nanosec
        values: list[object] = [CDR_LE_HEADER, 0, 0]
        offset = _HEADER + 8

        def pad(to: int) -> None:
            nonlocal offset
            aligned = _align(offset, to)
            if aligned > offset:
                fmt.append(f"{aligned - offset}x")
            offset = aligned

        def count(value: int) -> None:
            nonlocal offset
            pad(4)
            fmt.append("I")
            values.append(value)
            offset += 4

        def string(text: str) -> None:
            nonlocal offset
            raw = text.encode() + b"\0"
            fmt.append(f"I{len(raw)}s")
            values.extend((len(raw), raw))
            offset += 4 + len(raw)

        string(frame_id)
        count(len(self.name))
        for name_text in self.name:
            pad(4)
            string(name_text)
        arrays: list[tuple[int, int]] = []  # (offset, count) of position, velocity, effort
        for length in self.lengths:
            count(length)
            if length:
                pad(8)
                fmt.append(f"{length}d")
                values += [0.0] * length
            arrays.append((offset, length))
            offset += 8 * length
        template = struct.pack("".join(fmt), *values)
        self.size = len(template)
        self._template = template
        self._arrays = tuple(arrays)
        # The constant runs: the header, then what lies between the stamp and each
        # array, and after the last (a run may be empty).
        starts = [0, _HEADER + 8] + [at + 8 * length for at, length in arrays]
        ends = [_HEADER] + [at for at, _ in arrays] + [self.size]
        runs = list(zip(starts, ends))
        self._constants = tuple(template[a:b] for a, b in runs)
        # What read compares: the runs, joined where no number lies between them.
        checks: list[tuple[int, int]] = []
        for a, b in runs:
            if checks and checks[-1][1] == a:
                checks[-1] = (checks[-1][0], b)
            elif b > a:
                checks.append((a, b))
        self._checks = tuple((a, b, template[a:b]) for a, b in checks)
        p, v, e = self.lengths
        n = [b - a for a, b in runs[1:]]
        self._pack = struct.Struct(f"<4siI{n[0]}s{p}d{n[1]}s{v}d{n[2]}s{e}d{n[3]}s").pack
        self._unpack = struct.Struct(f"<4xiI{n[0]}x{p}d{n[1]}x{v}d{n[2]}x{e}d{n[3]}x").unpack
        self._slices = (slice(2, 2 + p), slice(2 + p, 2 + p + v), slice(2 + p + v, 2 + p + v + e))

    def encode(
        self,
        stamp_ns: int,
        position: tuple[float, ...] | list[float] = (),
        velocity: tuple[float, ...] | list[float] = (),
        effort: tuple[float, ...] | list[float] = (),
    ) -> bytes:
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        p, v, e = self.lengths
        if len(position) != p or len(velocity) != v or len(effort) != e:
            raise ValueError("JointState shape differs from the encoder's")
        header, c1, c2, c3, c4 = self._constants
        return self._pack(header, sec, nanosec, c1, *position, c2, *velocity, c3, *effort, c4)

    def encode_many(
        self,
        stamps_ns: npt.ArrayLike,
        position: npt.ArrayLike = (),
        velocity: npt.ArrayLike = (),
        effort: npt.ArrayLike = (),
    ) -> npt.NDArray[np.uint8]:
        """:meth:`encode` of n messages at once, as the rows of an (n, size) byte array:
        row k is ``encode(stamps_ns[k], position[k], velocity[k], effort[k])``, byte for
        byte (the same template; each array an (n, length) array of numbers, which are
        written as the doubles ``float()`` gives, as :meth:`encode`'s ``struct`` does)."""
        stamps = _stamp_bytes(stamps_ns)
        n = len(stamps)
        out = np.empty((n, self.size), dtype=np.uint8)
        out[:] = np.frombuffer(self._template, dtype=np.uint8)
        out[:, _HEADER : _HEADER + 8] = stamps
        for (at, length), values in zip(self._arrays, (position, velocity, effort), strict=True):
            numbers = np.asarray(values, dtype="<f8")
            if numbers.size != n * length:
                raise ValueError("JointState shape differs from the encoder's")
            if length:
                block = np.ascontiguousarray(numbers.reshape(n, length))
                out[:, at : at + 8 * length] = block.view(np.uint8).reshape(n, 8 * length)
        return out

    def read(self, buf: bytes) -> JointStateRecord:
        """``decode_joint_state(buf, with_names=False)``, in one ``struct`` step when the
        message has exactly this encoder's bytes but for the stamp and the numbers
        (little-endian, these names, these array lengths, zero padding), as every
        message of the loop does; any other goes the general way, so the result never
        depends on which way was taken."""
        if len(buf) == self.size:
            for a, b, constant in self._checks:
                if buf[a:b] != constant:
                    break
            else:
                fields = self._unpack(buf)
                position, velocity, effort = self._slices
                # The record made from its fields' tuple: half the time of calling
                # its class (a NamedTuple's __new__ is Python).
                return make_record(
                    JointStateRecord,
                    (
                        fields[0] * 1_000_000_000 + fields[1],
                        (),
                        fields[position],
                        fields[velocity],
                        fields[effort],
                    ),
                )
        return decode_joint_state(buf, with_names=False)


_TIME_ONLY = struct.Struct("<4siI")


def encode_time_only(stamp_ns: int) -> bytes:
    """A message that is just a builtin_interfaces/Time, e.g. rosgraph_msgs/Clock."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return _TIME_ONLY.pack(CDR_LE_HEADER, sec, nanosec)


def encode_time_only_many(stamps_ns: npt.ArrayLike) -> npt.NDArray[np.uint8]:
    """:func:`encode_time_only` of n stamps, as the rows of an (n, 12) byte array."""
    stamps = _stamp_bytes(stamps_ns)
    out = np.empty((len(stamps), _TIME_ONLY.size), dtype=np.uint8)
    out[:, :_HEADER] = np.frombuffer(CDR_LE_HEADER, dtype=np.uint8)
    out[:, _HEADER:] = stamps
    return out


def encode_uint64(value: int) -> bytes:
    """std_msgs/UInt64 (e.g. the stage's end-of-run marker)."""
    return struct.pack("<4sQ", CDR_LE_HEADER, value)


def decode_uint64(buf: bytes) -> int:
    """std_msgs/UInt64.data."""
    try:
        (value,) = struct.unpack_from(_endian(buf) + "Q", buf, _HEADER)
    except struct.error:
        raise LogError(f"a {len(buf)}-byte message is too short for a UInt64") from None
    return int(value)


# --------------------------------------------------------------------------- ParameterEvent

ParameterPlain = bool | int | float | str | bytes | list[bool] | list[int] | list[float] | list[str]


class ParameterEventRecord(NamedTuple):
    """rcl_interfaces/ParameterEvent with the values as Python values (NOT_SET is None)."""

    stamp_ns: int
    node: str
    new_parameters: dict[str, ParameterPlain | None]
    changed_parameters: dict[str, ParameterPlain | None]
    deleted_parameters: tuple[str, ...]


class _Reader:
    """Sequential CDR reads with the payload-relative alignment."""

    def __init__(self, buf: bytes):
        self.buf = buf
        self.e = _endian(buf)
        self.offset = _HEADER

    def unpack(self, fmt: str, size: int) -> tuple[Any, ...]:
        self.offset = _align(self.offset, size)
        values = struct.unpack_from(self.e + fmt, self.buf, self.offset)
        self.offset += struct.calcsize(self.e + fmt)
        return values

    def u32(self) -> int:
        return int(self.unpack("I", 4)[0])

    def string(self) -> str:
        length = self.u32()
        end = self.offset + length
        if length == 0 or end > len(self.buf) or self.buf[end - 1] != 0:
            raise LogError(f"CDR string of length {length} at byte {self.offset} is malformed")
        text = self.buf[self.offset : end - 1].decode("utf-8")
        self.offset = end
        return text

    def sequence(self, fmt: str, size: int) -> list[Any]:
        count = self.u32()
        if count == 0:
            return []
        if count > len(self.buf):
            raise LogError(f"CDR sequence of {count} elements in a {len(self.buf)}-byte message")
        return list(self.unpack(f"{count}{fmt}", size))


def _parameter_value(r: _Reader) -> ParameterPlain | None:
    kind, boolean = r.unpack("B?", 1)
    (integer,) = r.unpack("q", 8)
    (double,) = r.unpack("d", 8)
    string = r.string()
    byte_array = bytes(r.sequence("B", 1))
    bool_array = r.sequence("?", 1)
    integer_array = r.sequence("q", 8)
    double_array = r.sequence("d", 8)
    string_array = [r.string() for _ in range(r.u32())]
    values = (
        None,
        boolean,
        integer,
        double,
        string,
        byte_array,
        bool_array,
        integer_array,
        double_array,
        string_array,
    )
    if not isinstance(kind, int) or kind >= len(values):
        raise LogError(f"parameter value of unknown type {kind!r}")
    value: ParameterPlain | None = values[kind]
    return value


def _parameters(r: _Reader) -> dict[str, ParameterPlain | None]:
    out: dict[str, ParameterPlain | None] = {}
    for _ in range(r.u32()):
        name = r.string()
        out[name] = _parameter_value(r)
    return out


def decode_parameter_event(buf: bytes) -> ParameterEventRecord:
    try:
        r = _Reader(buf)
        sec, nanosec = r.unpack("iI", 4)
        node = r.string()
        new = _parameters(r)
        changed = _parameters(r)
        deleted = tuple(r.string() for _ in range(r.u32()))
    except (struct.error, UnicodeDecodeError, LogError) as exc:
        raise LogError(f"malformed rcl_interfaces/ParameterEvent: {exc}") from None
    return ParameterEventRecord(
        stamp_ns=int(sec) * 1_000_000_000 + int(nanosec),
        node=node,
        new_parameters=new,
        changed_parameters=changed,
        deleted_parameters=deleted,
    )


# --------------------------------------------------------------------------- DiagnosticArray

DIAGNOSTIC_LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


class DiagnosticStatusRecord(NamedTuple):
    """One diagnostic_msgs/DiagnosticStatus of a DiagnosticArray."""

    stamp_ns: int
    """The array's header stamp (the publishing node's clock)."""
    level: int
    name: str
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...]


def decode_diagnostic_array(buf: bytes) -> list[DiagnosticStatusRecord]:
    """diagnostic_msgs/DiagnosticArray: std_msgs/Header header, DiagnosticStatus[] status
    (byte level, string name, message, hardware_id, KeyValue[] values)."""
    try:
        r = _Reader(buf)
        sec, nanosec = r.unpack("iI", 4)
        r.string()  # frame_id
        stamp = int(sec) * 1_000_000_000 + int(nanosec)
        out = []
        for _ in range(r.u32()):
            (level,) = r.unpack("B", 1)
            name, message, hardware_id = r.string(), r.string(), r.string()
            values = tuple((r.string(), r.string()) for _ in range(r.u32()))
            out.append(
                DiagnosticStatusRecord(stamp, int(level), name, message, hardware_id, values)
            )
    except (struct.error, UnicodeDecodeError, LogError) as exc:
        raise LogError(f"malformed diagnostic_msgs/DiagnosticArray: {exc}") from None
    return out

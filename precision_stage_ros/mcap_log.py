"""MCAP logs in the rosbag2 layout: writing raw CDR, reading a run back.

ROS-free: the writer takes serialized messages (bytes) as rclpy hands them
out with ``raw=True``, and the reader decodes this package's JointStates with
:mod:`precision_stage_ros.cdr`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Iterable, Mapping

import numpy as np

from .cdr import decode_joint_state
from .errors import LogError
from .msgdef import concatenated_definition

JOINT_STATE = "sensor_msgs/msg/JointState"

_COMPRESSION = {"zstd": "ZSTD", "lz4": "LZ4", "none": "NONE"}


@dataclass(frozen=True, kw_only=True)
class QosDescription:
    """The QoS a publisher offered, as rosbag2 records it per channel."""

    history: str = "keep_all"
    depth: int = 0
    reliability: str = "reliable"
    durability: str = "volatile"

    def offered_qos_profiles_yaml(self) -> str:
        infinite = "    sec: 2147483647\n    nsec: 4294967295\n"
        return (
            f"- history: {self.history}\n"
            f"  depth: {self.depth}\n"
            f"  reliability: {self.reliability}\n"
            f"  durability: {self.durability}\n"
            f"  deadline:\n{infinite}"
            f"  lifespan:\n{infinite}"
            f"  liveliness: automatic\n"
            f"  liveliness_lease_duration:\n{infinite}"
            f"  avoid_ros_namespace_conventions: false\n"
        )


class McapLogWriter:
    """A ros2-profile MCAP file of raw CDR messages."""

    def __init__(self, path: str | Path, *, compression: str = "zstd",
                 chunk_size_bytes: int = 1 << 20, library: str = "precision_stage_ros"):
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        if compression not in _COMPRESSION:
            raise LogError(f"compression: value {compression!r} is not one of "
                           f"{', '.join(_COMPRESSION)}")
        try:
            self._file: IO[bytes] = self.path.open("wb")
        except OSError as exc:
            raise LogError(f"cannot write log {str(self.path)!r}: {exc.strerror}") from None
        self._writer = Writer(self._file, chunk_size=chunk_size_bytes,
                              compression=CompressionType[_COMPRESSION[compression]])
        self._guard(self._writer.start, "ros2", library)
        self._schemas: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self.message_counts: dict[str, int] = {}
        self._topic_of: dict[int, str] = {}
        self.closed = False

    def _guard(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except OSError as exc:
            # A full disk or a vanished directory: say so at once, never lose silently.
            raise LogError(f"writing log {str(self.path)!r} failed: "
                           f"{exc.strerror or exc}") from None

    def add_topic(self, topic: str, type_name: str, *,
                  qos: QosDescription | None = None) -> int:
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            schema_id = self._guard(self._writer.register_schema, type_name, "ros2msg",
                                    concatenated_definition(type_name).encode())
            self._schemas[type_name] = schema_id
        metadata = {"offered_qos_profiles": (qos or QosDescription()).offered_qos_profiles_yaml()}
        channel_id: int = self._guard(self._writer.register_channel, topic, "cdr", schema_id,
                                      metadata)
        self._sequence[channel_id] = 0
        self._topic_of[channel_id] = topic
        self.message_counts[topic] = 0
        return channel_id

    def write(self, channel_id: int, log_time_ns: int, data: bytes,
              publish_time_ns: int | None = None) -> None:
        seq = self._sequence[channel_id]
        self._guard(self._writer.add_message, channel_id, log_time_ns, data,
                    log_time_ns if publish_time_ns is None else publish_time_ns, seq)
        self._sequence[channel_id] = seq + 1
        self.message_counts[self._topic_of[channel_id]] += 1

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        self._guard(self._writer.add_metadata, name, dict(values))

    def close(self) -> None:
        """Finish the file: last chunk, summary and indices."""
        if self.closed:
            return
        self.closed = True
        try:
            self._guard(self._writer.finish)
        finally:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()


# --------------------------------------------------------------------------- reading


@dataclass(kw_only=True)
class JointStateSeries:
    """One JointState topic as arrays, in arrival order."""

    stamp_ns: np.ndarray
    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    def __len__(self) -> int:
        return int(self.stamp_ns.size)

    def column(self, name: str) -> np.ndarray:
        """The ``position`` element labelled ``name`` (named-vector topics)."""
        try:
            index = self.names.index(name)
        except ValueError:
            raise LogError(f"no element {name!r} in {list(self.names)!r}") from None
        return self.position[:, index]


@dataclass(kw_only=True)
class LoggedRun:
    path: Path
    topics: dict[str, str] = field(default_factory=dict)
    """topic → type name, for every channel in the file."""
    counts: dict[str, int] = field(default_factory=dict)
    series: dict[str, JointStateSeries] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    used_summary: bool = True

    def joint_states(self, topic: str) -> JointStateSeries:
        try:
            return self.series[topic]
        except KeyError:
            raise LogError(f"log {str(self.path)!r} has no topic {topic!r} "
                           f"(topics: {', '.join(sorted(self.topics)) or 'none'})") from None


def _stack(rows: list[tuple[float, ...]]) -> np.ndarray:
    if not rows:
        return np.zeros((0, 0))
    width = max(len(r) for r in rows)
    if all(len(r) == width for r in rows):
        return np.array(rows, dtype=float).reshape(len(rows), width)
    out = np.full((len(rows), width), math.nan)
    for i, r in enumerate(rows):
        out[i, :len(r)] = r
    return out


def read_log(path: str | Path, *, topics: Iterable[str] | None = None) -> LoggedRun:
    """Read the JointState topics of a log (all of them unless ``topics``)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = Path(path)
    wanted = None if topics is None else set(topics)
    run = LoggedRun(path=path)
    rows: dict[str, dict[str, list[Any]]] = {}
    try:
        handle = path.open("rb")
    except OSError as exc:
        raise LogError(f"cannot read log {str(path)!r}: {exc.strerror}") from None
    with handle:
        try:
            reader = make_reader(handle)
            for schema, channel, message in reader.iter_messages():
                run.topics[channel.topic] = schema.name if schema is not None else ""
                run.counts[channel.topic] = run.counts.get(channel.topic, 0) + 1
                if schema is None or schema.name != JOINT_STATE:
                    continue
                if wanted is not None and channel.topic not in wanted:
                    continue
                rec = decode_joint_state(message.data, with_names=channel.topic not in rows)
                cols = rows.get(channel.topic)
                if cols is None:
                    cols = rows[channel.topic] = {"stamp": [], "names": [rec.name], "p": [],
                                                  "v": [], "e": []}
                cols["stamp"].append(rec.stamp_ns)
                cols["p"].append(rec.position)
                cols["v"].append(rec.velocity)
                cols["e"].append(rec.effort)
            for record in reader.iter_metadata():
                run.metadata[record.name] = dict(record.metadata)
        except (McapError, ValueError, EOFError) as exc:
            raise LogError(f"{str(path)!r} is not a readable MCAP file: {exc}") from None
    for topic, cols in rows.items():
        run.series[topic] = JointStateSeries(
            stamp_ns=np.array(cols["stamp"], dtype=np.int64), names=cols["names"][0],
            position=_stack(cols["p"]), velocity=_stack(cols["v"]), effort=_stack(cols["e"]))
    return run

"""MCAP logs in the rosbag2 layout: reading a run back (:mod:`.mcap_log_writer` writes them).

ROS-free: the reader decodes this package's JointStates with :mod:`.cdr`, and the
run's facts from its records (:class:`RunRecord`, :class:`QosDescription`, which the
writer writes).
"""

from __future__ import annotations

import contextlib
import json
import math
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DamagedLog, LogError
from .cdr import (
    DiagnosticStatusRecord,
    JointStateRecord,
    ParameterEventRecord,
    decode_diagnostic_array,
    decode_joint_state,
    decode_parameter_event,
    joint_state_layout,
)
from .mcap_bulk import ChannelMessages
from .mcap_parse import Damage
from .mcap_reader import McapReader
from .topics import DIAGNOSTICS, JOINT_STATE, PARAMETERS_TOPIC, namespace_of

# The metadata record in which the writer says how the run ended.
RUN_RECORD = "precision_stage_run"


@dataclass(frozen=True, kw_only=True)
class RunRecord:
    """How a recording ended, as its writer saw it (metadata record RUN_RECORD).

    ``outcome``: ``complete`` (every per-sample topic holds the stage's sample
    count), ``incomplete`` (the stage ended the run but messages were missing
    when the logger gave up waiting), ``interrupted`` (SIGINT/SIGTERM before the
    end), ``stage_lost`` (the stage vanished mid-run without ending it).
    """

    outcome: str
    expected_samples: int | None
    """The sample count the stage announced at the end (None: it never did)."""
    reason: str = ""

    OUTCOMES = ("complete", "incomplete", "interrupted", "stage_lost")

    @property
    def complete(self) -> bool:
        return self.outcome == "complete"

    def as_metadata(self) -> dict[str, str]:
        return {
            "outcome": self.outcome,
            "reason": self.reason,
            "expected_samples": "" if self.expected_samples is None else str(self.expected_samples),
        }

    @classmethod
    def from_metadata(cls, values: Mapping[str, str]) -> RunRecord:
        outcome = values.get("outcome", "")
        if outcome not in cls.OUTCOMES:
            raise LogError(
                f"run record: outcome {outcome!r} is not one of {', '.join(cls.OUTCOMES)}"
            )
        text = values.get("expected_samples", "")
        try:
            expected = int(text) if text else None
        except ValueError:
            raise LogError(f"run record: expected_samples {text!r} is not an integer") from None
        return cls(outcome=outcome, expected_samples=expected, reason=values.get("reason", ""))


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


# --------------------------------------------------------------------------- reading


@dataclass(kw_only=True)
class JointStateSeries:
    """One JointState topic as arrays, in file order."""

    stamp_ns: np.ndarray
    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    undecodable: tuple[int, ...] = ()
    """Where messages that do not decode as a JointState sat: for each, the index of
    the decoded message that followed it. They are left out of the arrays."""

    def __len__(self) -> int:
        return int(self.stamp_ns.size)

    @staticmethod
    def empty() -> JointStateSeries:
        """No messages (a topic a window of a log does not hold)."""
        none = np.zeros((0, 0))
        return JointStateSeries(
            stamp_ns=np.zeros(0, dtype=np.int64),
            names=(),
            position=none,
            velocity=none,
            effort=none,
        )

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
    namespace: str = ""
    """The namespace the nodes ran in ("" for none). Topics, parameter records and
    node names are keyed as without one: ``/stage/encoder``, ``controller``."""
    parameter_events: list[ParameterEventRecord] = field(default_factory=list)
    """The parameter records on PARAMETERS_TOPIC, in file order: each node's start
    snapshot and the controller's changes as they took effect."""
    undecodable_parameter_events: int = 0
    diagnostics: list[DiagnosticStatusRecord] = field(default_factory=list)
    """Every status on /diagnostics (wall-clock health reports: not the run's data)."""
    undecodable_diagnostics: int = 0
    complete: bool = True
    """False when the file ended early (no summary): it was read up to its last whole chunk."""
    problem: str = ""
    damage: list[Damage] = field(default_factory=list)
    """Parts of the file that are damaged: those ``lost`` (read with ``allow_damage``)
    are left out of ``series`` and ``counts``; the others (an index, the summary)
    lost nothing."""

    @property
    def run_record(self) -> RunRecord | None:
        """How the writer says the run ended; None for a log without the record (a
        writer killed before it finished, or an older version)."""
        values = self.metadata.get(RUN_RECORD)
        if values is None:
            return None
        try:
            return RunRecord.from_metadata(values)
        except LogError as exc:
            raise LogError(f"log {str(self.path)!r}: {exc}") from None

    def node_name(self, node: str) -> str:
        """The fully qualified name of one of our nodes in this run: /axis1/controller."""
        return f"{self.namespace}/{node}"

    def parameters(self, node: str) -> dict[str, object]:
        """A node's logged parameters (metadata record ``node``)."""
        record = self.metadata.get(node)
        if record is None:
            raise LogError(f"log {str(self.path)!r} records no parameters for node {node!r}")
        try:
            return {name: json.loads(text) for name, text in record.items()}
        except ValueError as exc:
            raise LogError(
                f"log {str(self.path)!r}: parameters of {node!r} are not JSON: {exc}"
            ) from None

    def joint_states(self, topic: str) -> JointStateSeries:
        try:
            return self.series[topic]
        except KeyError:
            raise LogError(
                f"log {str(self.path)!r} has no {topic} messages "
                f"(topics: {', '.join(sorted(self.topics)) or 'none'})"
            ) from None


def _stack(rows: list[tuple[float, ...]]) -> np.ndarray:
    if not rows:
        return np.zeros((0, 0))
    width = max(len(r) for r in rows)
    if all(len(r) == width for r in rows):
        return np.array(rows, dtype=float).reshape(len(rows), width)
    out = np.full((len(rows), width), math.nan)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out


def _joint_states(messages: list[bytes] | ChannelMessages) -> JointStateSeries:
    """Decode many JointStates: one numpy view when they share a layout, else one by one
    (leaving out, and noting where, any message that does not decode). The reader's
    :class:`ChannelMessages` may hold them as one (count, size) array already."""
    blob = messages.rows if isinstance(messages, ChannelMessages) else None
    head = blob[0].tobytes() if blob is not None else _as_list(messages)[0]
    try:
        first = decode_joint_state(head)
        layout = joint_state_layout(head)
    except (LogError, struct.error):
        layout = None
    if layout is not None and blob is None:
        datas = _as_list(messages)
        if all(len(d) == len(head) for d in datas):
            blob = np.frombuffer(b"".join(datas), dtype=np.uint8).reshape(len(datas), len(head))
    if layout is not None and blob is not None:
        prefix_end = layout[0][0]
        if (blob[:, 12:prefix_end] == blob[0, 12:prefix_end]).all():
            count_rows = blob.shape[0]
            sec = blob[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
            nsec = blob[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
            arrays = [
                blob[:, off : off + 8 * count].copy().view("<f8")
                if count
                else np.zeros((count_rows, 0))
                for off, count in layout
            ]
            return JointStateSeries(
                stamp_ns=sec * 1_000_000_000 + nsec,
                names=first.name,
                position=arrays[0],
                velocity=arrays[1],
                effort=arrays[2],
            )
    datas = _as_list(messages)
    records: list[JointStateRecord] = []
    undecodable: list[int] = []
    names: tuple[str, ...] | None = None
    for data in datas:
        try:
            record = decode_joint_state(data, with_names=names is None)
        except LogError:
            undecodable.append(len(records))
            continue
        if names is None:
            names = record.name
        records.append(record)
    return JointStateSeries(
        stamp_ns=np.array([r.stamp_ns for r in records], dtype=np.int64),
        names=names or (),
        position=_stack([r.position for r in records]),
        velocity=_stack([r.velocity for r in records]),
        effort=_stack([r.effort for r in records]),
        undecodable=tuple(undecodable),
    )


def _as_list(messages: list[bytes] | ChannelMessages) -> list[bytes]:
    return messages if isinstance(messages, list) else messages.as_bytes()


def _relative(topic: str) -> tuple[str, str | None]:
    """(topic keyed without the namespace of our nodes, that namespace or None)."""
    ns = namespace_of(topic)
    return (topic[len(ns) :] if ns else topic), ns


def read_log(
    path: str | Path,
    *,
    topics: Iterable[str] | None = None,
    allow_damage: bool = False,
    window: tuple[int, int] | None = None,
    reader: McapReader | None = None,
) -> LoggedRun:
    """Read a log, every checksum checked (:mod:`precision_stage_ros.mcap_reader`).

    A file whose writer was killed has no summary; it is scanned and reads up to
    its last whole chunk (``complete`` is then False and ``problem`` says why).
    A part whose checksum disagrees raises :class:`DamagedLog`, naming it, unless
    ``allow_damage``: then its messages are left out and ``damage`` lists it.

    ``window`` = (start, end) log times: only the messages logged in [start, end),
    series, counts and parameter records alike (a long log a window at a time:
    :func:`log_windows`). Only a whole file is read so (:meth:`McapReader.indexed`).
    ``reader``: the file already open (its summary read and checked once for all
    the windows); it is left open.
    """
    path = Path(path)
    wanted = None if topics is None else set(topics)
    run = LoggedRun(path=path, complete=False)
    kept: dict[int, list[bytes]] = {}  # channel id → messages, of the JointStates wanted
    rows: dict[int, ChannelMessages] = {}  # the same, read through the indexes
    counted: dict[int, int] = {}  # channel id → messages, of the other channels
    events: list[bytes] = []
    diagnostics: list[bytes] = []
    # Decided once per channel: a topic's name is not parsed again per message.
    event_channels: set[int] = set()
    diagnostic_channels: set[int] = set()
    opened = McapReader(path) if reader is None else contextlib.nullcontext(reader)
    with opened as reader:
        by_channel = reader.messages_by_channel(window)
        if by_channel is None and window is not None:
            raise LogError(f"log {str(path)!r} is not whole: it cannot be read a window at a time")
        if by_channel is not None:  # a whole file: by channel, located through its indexes
            for channel_id, found in by_channel.items():
                schema = reader.schemas.get(found.channel.schema_id)
                topic = _relative(found.channel.topic)[0]
                if (
                    schema is not None
                    and schema.name == JOINT_STATE
                    and (wanted is None or topic in wanted)
                ):
                    rows[channel_id] = found
                else:
                    counted[channel_id] = len(found)
                    if topic == PARAMETERS_TOPIC:
                        events += found.as_bytes()
                    elif topic == DIAGNOSTICS:
                        diagnostics += found.as_bytes()
        for channel, _, payload in () if by_channel is not None else reader.messages():
            bucket = kept.get(channel.id)
            if bucket is None and channel.id not in counted:
                schema = reader.schemas.get(channel.schema_id)
                topic = _relative(channel.topic)[0]
                if (
                    schema is not None
                    and schema.name == JOINT_STATE
                    and (wanted is None or topic in wanted)
                ):
                    bucket = kept[channel.id] = []
                else:
                    counted[channel.id] = 0
                    if topic == PARAMETERS_TOPIC:
                        event_channels.add(channel.id)
                    elif topic == DIAGNOSTICS:
                        diagnostic_channels.add(channel.id)
            if bucket is not None:
                bucket.append(payload)
            else:
                counted[channel.id] += 1
                if channel.id in event_channels:
                    events.append(payload)
                elif channel.id in diagnostic_channels:
                    diagnostics.append(payload)
        channels = dict(reader.channels)
        schemas = {i: s.name for i, s in reader.schemas.items()}
        metadata = dict(reader.metadata)
        run.complete = reader.reached_data_end and not reader.problem
        run.problem = reader.problem
        run.damage = list(reader.damage)
        if reader.reached_data_end and not reader.has_footer:
            # The data is whole (its DataEnd was reached), the end of the file is not:
            # cut short after the data, by as little as a byte. Nothing is lost; say so.
            run.damage.append(
                Damage(
                    place=f"the end of the file (at byte {reader.size})",
                    reason="it lacks its footer and closing magic (the file was cut short "
                    "after its data); the file was read by scanning",
                    lost=False,
                )
            )
    if not channels and (run.problem or run.damage):
        why = run.problem or run.damage[0].describe()
        raise LogError(f"{str(path)!r} is not a readable MCAP file: {why}")
    lost = [d for d in run.damage if d.lost]
    if lost and not allow_damage:
        raise DamagedLog(path, lost)
    namespace: str | None = None
    for channel in channels.values():
        topic, ns = _relative(channel.topic)
        if ns is not None:  # one of our topics: keyed without the namespace
            if namespace is None:
                namespace = ns
            elif ns != namespace:
                raise LogError(
                    f"log {str(path)!r} holds the topics of nodes in two "
                    f"namespaces ({namespace or '/'} and {ns or '/'})"
                )
        run.topics.setdefault(topic, schemas.get(channel.schema_id, ""))
        run.counts[topic] = (
            run.counts.get(topic, 0)
            + counted.get(channel.id, 0)
            + len(kept.get(channel.id, ()))
            + (len(rows[channel.id]) if channel.id in rows else 0)
        )
    for payload in events:
        try:
            run.parameter_events.append(decode_parameter_event(payload))
        except LogError:  # recorded as it came; the rest still reads
            run.undecodable_parameter_events += 1
    for payload in diagnostics:
        try:
            run.diagnostics += decode_diagnostic_array(payload)
        except LogError:  # recorded as it came: counted, not read
            run.undecodable_diagnostics += 1
    if not run.complete and not run.problem:
        run.problem = "the file has no footer"
    # Parameter records are named after the node ("axis1/controller"): metadata
    # may come before the channels that tell the namespace.
    run.namespace = namespace or ""
    prefix = run.namespace.lstrip("/") + "/" if run.namespace else ""
    for name, values in metadata.items():
        run.metadata[name[len(prefix) :] if prefix and name.startswith(prefix) else name] = values
    for channel_id, datas in kept.items():
        topic = _relative(channels[channel_id].topic)[0]
        if datas:
            run.series[topic] = _joint_states(datas)
    for channel_id, found in rows.items():
        topic = _relative(channels[channel_id].topic)[0]
        if len(found):
            run.series[topic] = _joint_states(found)
    return run


def log_windows(
    path: str | Path, window_messages: int, *, whole_messages: int = 0
) -> list[tuple[int, int]] | None:
    """Consecutive [start, end) log-time windows of equal length covering a whole
    log's messages, about ``window_messages`` each (one window when it holds at most
    ``whole_messages``); None for a file that cannot be read so (not whole: it is
    read at once, as it always was)."""
    with McapReader(Path(path)) as reader:
        return reader_windows(reader, window_messages, whole_messages=whole_messages)


def reader_windows(
    reader: McapReader, window_messages: int, *, whole_messages: int = 0
) -> list[tuple[int, int]] | None:
    """:func:`log_windows` of a file already open."""
    span = reader.time_range()
    total = reader.message_count()
    if span is None:
        return None
    first, last = span
    count = 1 if total <= whole_messages else max(1, math.ceil(total / window_messages))
    edges = [first + (last + 1 - first) * i // count for i in range(count + 1)]
    return [(a, b) for a, b in zip(edges, edges[1:]) if b > a]

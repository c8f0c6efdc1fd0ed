"""What ``precision-stage play`` publishes, and when (ROS-free).

A :class:`Playback` is a log's messages in log-time order, each with the topic it
goes out on (after ``--topics``/``--exclude``, ``--remap`` and ``--namespace``),
its type and the QoS its publisher offered when it was recorded. The
:class:`Pacer` maps log time to wall time at a rate, with pauses; it takes the
clock as an argument, so it is tested without sleeping. The ROS side
(:mod:`precision_stage_ros.ros.player`) only creates the publishers and
publishes the bytes.

The log is read with every CRC checked: a damaged chunk is left out and named
(it is never published as garbage).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..errors import ConfigError, LogError
from .mcap_parse import Damage
from .mcap_reader import McapReader
from .topics import CLOCK_TOPIC

RATE_RANGE = (0.1, 100.0)
NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class Qos:
    """A recorded publisher's QoS (the part a subscriber's match depends on)."""

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"


_ENUMS = {
    # rosbag2 wrote the policies as numbers before Iron, as names since.
    "history": {1: "keep_last", 2: "keep_all", 0: "keep_last", 3: "keep_last"},
    "reliability": {1: "reliable", 2: "best_effort", 0: "reliable", 3: "reliable"},
    "durability": {1: "transient_local", 2: "volatile", 0: "volatile", 3: "volatile"},
}


def parse_offered_qos(text: str | None) -> Qos:
    """The first profile of a channel's ``offered_qos_profiles`` (rosbag2's YAML);
    the defaults of a ROS publisher when there is none."""
    if not text:
        return Qos()
    try:
        profiles = yaml.safe_load(text)
    except yaml.YAMLError:
        return Qos()
    if not isinstance(profiles, list) or not profiles or not isinstance(profiles[0], dict):
        return Qos()
    profile = profiles[0]
    values: dict[str, object] = {}
    for key, names in _ENUMS.items():
        raw = profile.get(key)
        if isinstance(raw, int):
            values[key] = names.get(raw, getattr(Qos, key))
        elif isinstance(raw, str) and raw.lower() in set(names.values()) | {"system_default"}:
            values[key] = getattr(Qos, key) if raw.lower() == "system_default" else raw.lower()
    depth = profile.get("depth")
    if isinstance(depth, int) and depth >= 0:
        values["depth"] = depth
    return Qos(**values)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Outlet:
    """One played topic."""

    recorded_topic: str
    topic: str
    """Where it is published (after remap and namespace)."""
    type_name: str
    qos: Qos


@dataclass
class Playback:
    path: Path
    outlets: dict[str, Outlet]
    """recorded topic → outlet, for the topics played."""
    messages: list[tuple[int, str, bytes]]
    """(log time ns, recorded topic, serialized message), in log-time order."""
    start_ns: int
    """Log time the playback starts at (the first message, plus --start-offset)."""
    end_ns: int
    damage: list[Damage] = field(default_factory=list)

    @property
    def has_clock(self) -> bool:
        return CLOCK_TOPIC in self.outlets

    def counts(self) -> dict[str, int]:
        out = dict.fromkeys(self.outlets, 0)
        for _, topic, _ in self.messages:
            out[topic] += 1
        return out


def check_rate(rate: float) -> float:
    low, high = RATE_RANGE
    if not (math.isfinite(rate) and low <= rate <= high):
        raise ConfigError(f"--rate: value {rate!r} must be between {low:g} and {high:g}")
    return rate


def parse_remaps(items: Sequence[str]) -> dict[str, str]:
    remaps: dict[str, str] = {}
    for item in items:
        source, sep, target = item.partition(":=")
        if not sep or not source or not target:
            raise ConfigError(f"--remap: {item!r} is not FROM:=TO")
        for name in (source, target):
            if not name.startswith("/"):
                raise ConfigError(f"--remap: {name!r} in {item!r} is not an absolute topic name")
        remaps[source] = target
    return remaps


def _namespaced(topic: str, namespace: str) -> str:
    if not namespace or topic == CLOCK_TOPIC:
        return topic  # /clock is global, as ROS has it
    return namespace.rstrip("/") + topic


def _check_options(namespace: str, start_offset_s: float, duration_s: float | None) -> None:
    if namespace and not namespace.startswith("/"):
        raise ConfigError(f"--namespace: {namespace!r} must start with /")
    if not (math.isfinite(start_offset_s) and start_offset_s >= 0.0):
        raise ConfigError(f"--start-offset: value {start_offset_s!r} must be >= 0")
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ConfigError(f"--duration: value {duration_s!r} must be > 0")


def _check_names(
    path: Path,
    recorded: set[str],
    *,
    topics: Sequence[str],
    exclude: Sequence[str],
    remaps: dict[str, str],
) -> None:
    named = [(t, "--topics") for t in topics] + [(t, "--exclude") for t in exclude]
    for name, option in named + [(t, "--remap") for t in remaps]:
        if name not in recorded:
            raise ConfigError(
                f"{option}: {name!r} is not a topic of {str(path)!r} "
                f"(topics: {', '.join(sorted(recorded))})"
            )


def _check_one_stream_a_topic(outlets: dict[str, Outlet]) -> None:
    """ConfigError where two recorded topics would go out on one topic: two streams of
    one type would interleave unsaid, and of two types ROS cannot publish them at all
    (``--remap /stage/state:=/clock`` was an RCLError traceback: issue 25, R4)."""
    by_topic: dict[str, list[Outlet]] = {}
    for outlet in outlets.values():
        by_topic.setdefault(outlet.topic, []).append(outlet)
    for topic, sharing in sorted(by_topic.items()):
        if len(sharing) > 1:
            named = " and ".join(f"{o.recorded_topic} ({o.type_name})" for o in sharing)
            raise ConfigError(
                f"--remap: {named} would both be played on {topic}; remap one elsewhere, "
                "or leave one out with --exclude"
            )


def load_playback(
    path: str | Path,
    *,
    topics: Sequence[str] = (),
    exclude: Sequence[str] = (),
    remaps: dict[str, str] | None = None,
    namespace: str = "",
    start_offset_s: float = 0.0,
    duration_s: float | None = None,
) -> Playback:
    """The messages to play. Every name given (``topics``, ``exclude``, a remap's
    FROM) must be a topic of the log; ``start_offset_s`` must be inside it."""
    path = Path(path)
    remaps = remaps or {}
    _check_options(namespace, start_offset_s, duration_s)
    messages: list[tuple[int, str, bytes]] = []
    with McapReader(path) as reader:
        for channel, log_ns, data in reader.messages():
            messages.append((log_ns, channel.topic, data))
        channels = list(reader.channels.values())
        schemas = {i: s.name for i, s in reader.schemas.items()}
        damage = list(reader.damage)
        problem = reader.problem
    if not channels:
        raise LogError(f"{str(path)!r} holds no channels" + (f" ({problem})" if problem else ""))
    foreign = sorted(c.topic for c in channels if c.message_encoding != "cdr")
    if foreign:
        raise LogError(
            f"{str(path)!r} is not a ROS 2 log: topics {', '.join(foreign[:5])} are not CDR"
        )
    recorded = {c.topic: c for c in channels}
    _check_names(path, set(recorded), topics=topics, exclude=exclude, remaps=remaps)
    chosen = [t for t in recorded if (not topics or t in topics) and t not in exclude]
    outlets = {
        t: Outlet(
            recorded_topic=t,
            topic=_namespaced(remaps.get(t, t), namespace),
            type_name=schemas.get(recorded[t].schema_id, ""),
            qos=parse_offered_qos(recorded[t].metadata.get("offered_qos_profiles")),
        )
        for t in chosen
    }
    for outlet in outlets.values():
        if not outlet.type_name:
            raise LogError(f"{str(path)!r}: topic {outlet.recorded_topic} has no message type")
    _check_one_stream_a_topic(outlets)
    # Log-time order; the file's order among equal times (the recorder's order).
    messages.sort(key=lambda m: m[0])
    if not messages:
        raise LogError(f"{str(path)!r} holds no messages")
    first_ns, last_ns = messages[0][0], messages[-1][0]
    start_ns = first_ns + round(start_offset_s * NS_PER_S)
    if start_ns > last_ns:
        raise ConfigError(
            f"--start-offset: {start_offset_s:g} s is past the end of the log "
            f"({(last_ns - first_ns) / NS_PER_S:g} s long)"
        )
    end_ns = last_ns if duration_s is None else min(last_ns, start_ns + round(duration_s * 1e9))
    played = [m for m in messages if m[1] in outlets and start_ns <= m[0] <= end_ns]
    return Playback(
        path=path,
        outlets=outlets,
        messages=played,
        start_ns=start_ns,
        end_ns=end_ns,
        damage=damage,
    )


class Pacer:
    """Log time → wall time: ``wall = wall₀ + (log − log₀) / rate``, paused time
    left out. ``rate`` None: as fast as possible (every message is due at once)."""

    def __init__(self, log_start_ns: int, wall_start_s: float, rate: float | None):
        self.log_start_ns = log_start_ns
        self.wall_start_s = wall_start_s
        self.rate = rate
        self.paused_at: float | None = None

    def due_s(self, log_ns: int) -> float:
        """Wall time at which the message of ``log_ns`` is due."""
        if self.rate is None:
            return self.wall_start_s
        return self.wall_start_s + (log_ns - self.log_start_ns) / NS_PER_S / self.rate

    def pause(self, now_s: float) -> None:
        if self.paused_at is None:
            self.paused_at = now_s

    def resume(self, now_s: float) -> None:
        if self.paused_at is not None:
            self.wall_start_s += now_s - self.paused_at
            self.paused_at = None

    @property
    def paused(self) -> bool:
        return self.paused_at is not None

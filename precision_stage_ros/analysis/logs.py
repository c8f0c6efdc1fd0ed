"""From a log to its run: recognising our logs, the scenario they record, what
happened between samples, and whether the log is the whole run."""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import ConfigError, LogError
from ..io.mcap_log import JointStateSeries, LoggedRun, read_log, reader_windows
from ..io.mcap_reader import McapReader
from ..io.topics import COMMAND, ENCODER, ESTIMATES, STATE, STATUS, TYPES, sample_index
from ..params.config import Scenario
from ..params.schema import CONTROLLER_SCHEMA, STAGE_SCHEMA, ParamSpec, spec_by_name
from ..params.values import (
    ControllerParams,
    check_consistent,
    controller_params_from_values,
    stage_params_from_values,
)


def open_run(
    path: str | Path, *, allow_damage: bool = False, reader: McapReader | None = None
) -> LoggedRun:
    """Read a log and check that it is one of ours, with a clear error if not.
    A damaged log is refused (:class:`DamagedLog`) unless ``allow_damage``; then
    its damaged parts are left out and ``damage`` names them."""
    run = read_log(path, allow_damage=allow_damage, reader=reader)
    check_ours(run)
    return run


def check_ours(run: LoggedRun, decoded: Mapping[str, int] | None = None) -> None:
    """LogError unless ``run`` (a whole log's topics and counts) is one of ours.
    ``decoded``: the JointStates per topic that decode (default: ``run.series``'s)."""
    path = run.path
    if decoded is None:
        decoded = {topic: len(series) for topic, series in run.series.items()}
    if ENCODER not in run.topics or run.counts.get(ENCODER, 0) == 0:
        ours = set(TYPES)
        foreign = sorted(
            t for t in run.topics if t not in ours and t not in ("/parameter_events", "/rosout")
        )
        if foreign:
            shown = ", ".join(foreign[:5]) + (" …" if len(foreign) > 5 else "")
            raise LogError(
                f"{str(path)!r} has no {ENCODER} messages and unknown topics "
                f"({shown}): it was not written by precision_stage_ros"
            )
        raise LogError(f"{str(path)!r} has no {ENCODER} messages")
    for topic in (ENCODER, STATUS, COMMAND, ESTIMATES):
        if run.counts.get(topic, 0) == 0:
            raise LogError(f"{str(path)!r} has no {topic} messages")
        if topic in decoded and not decoded[topic]:
            raise LogError(
                f"{str(path)!r}: none of the {run.counts[topic]} messages on "
                f"{topic} decodes as a JointState"
            )


def known_values(schema: Sequence[ParamSpec], values: Mapping[str, object]) -> dict[str, object]:
    names = spec_by_name(schema)
    return {name: value for name, value in values.items() if name in names}


def logged_scenario(run: LoggedRun) -> Scenario:
    """The stage and controller parameters the log records."""
    try:
        stage_values = run.parameters("stage")
        controller_values = run.parameters("controller")
        # A log from an older version may lack parameters added since; they take
        # their defaults, which never change the behaviour of older runs.
        stage = stage_params_from_values(known_values(STAGE_SCHEMA, stage_values))
        controller = controller_params_from_values(
            known_values(CONTROLLER_SCHEMA, controller_values)
        )
    except ConfigError as exc:
        raise LogError(f"log {str(run.path)!r}: recorded parameters are invalid: {exc}") from None
    check_consistent(stage, controller)
    return Scenario(stage=stage, controller=controller, source=str(run.path))


def cut_short(run: LoggedRun, expected_samples: int) -> list[str]:
    """Why this log is not the whole run of its scenario (empty when it is): parts
    of it are damaged and left out, the file ends early, its writer says the run
    did not end well, or the stage's
    per-sample topics hold another count than the scenario's samples."""
    reasons = []
    lost = sum(1 for d in run.damage if d.lost)
    if lost:
        reasons.append(f"{lost} part(s) of the file are damaged (see the warnings)")
    if not run.complete:
        reasons.append(f"{run.problem}; read by scanning, up to the last whole chunk")
    record = run.run_record
    if record is not None and not record.complete:
        reasons.append(
            f"the logger says: {record.outcome.replace('_', ' ')}"
            + (f" ({record.reason})" if record.reason else "")
        )
    for topic in (ENCODER, STATE):
        count = run.counts.get(topic, 0)
        if topic == STATE and count == 0:
            continue  # a log of a controller driven without a stage
        if count < expected_samples:
            reasons.append(f"{topic} holds {count} of the scenario's {expected_samples} samples")
        elif count > expected_samples:
            reasons.append(
                f"{topic} holds {count} messages, more than the scenario's "
                f"{expected_samples} samples: messages of another run, or a "
                "log of two"
            )
    return reasons


def parameters_at(
    run: LoggedRun, base: ControllerParams, changes: Sequence[ParameterChange]
) -> ControllerParams:
    """The controller's parameters after ``changes`` (live changes, in sample order)
    took effect on top of its start values ``base``."""
    if not changes:
        return base
    from ..params.values import as_values

    values: dict[str, object] = dict(as_values(base))
    for change in changes:
        values.update(change.values)
    return controller_params_of(run, values)


# --------------------------------------------------------------------------- replay


@dataclass(frozen=True, kw_only=True)
class ParameterChange:
    """Controller parameters that took effect at one sample, as the log records them."""

    sample: int
    values: dict[str, object]


@dataclass(frozen=True, kw_only=True)
class Interventions:
    """What the log says happened to the controller between samples.

    ``starts`` holds the parameters of each controller process in order (a
    restart mid-run is a second start); the flags come from controller/status.
    """

    starts: list[dict[str, object]]
    changes: dict[int, dict[str, object]]
    started_at: frozenset[int]
    estimates_reset_at: frozenset[int]
    fault_reset_at: frozenset[int]
    watchdog_at: frozenset[int]

    @property
    def change_list(self) -> list[ParameterChange]:
        return [ParameterChange(sample=k, values=v) for k, v in sorted(self.changes.items())]


def flagged(status: JointStateSeries, name: str) -> frozenset[int]:
    if name not in status.names:  # a log from before the flag existed
        return frozenset()
    ks = status.column("sample_index")[status.column(name) > 0.5]
    return frozenset(int(k) for k in np.rint(ks).astype(np.int64).tolist())


STATUS_FLAGS = ("controller_started", "estimates_reset", "fault_reset", "watchdog_expired")
"""The controller/status flags that mark an intervention between two samples."""


def status_flags(status: JointStateSeries | None) -> dict[str, frozenset[int]]:
    """The samples each of :data:`STATUS_FLAGS` is set at (none without a status)."""
    if status is None or not len(status):
        return {name: frozenset() for name in STATUS_FLAGS}
    return {name: flagged(status, name) for name in STATUS_FLAGS}


class _FromRun:
    """The default of :func:`logged_interventions`'s ``first_encoder_ns``: the run's."""


_FROM_RUN = _FromRun()


def logged_interventions(
    run: LoggedRun,
    *,
    sample_rate_hz: float,
    node: str = "controller",
    flags: Mapping[str, Iterable[int]] | None = None,
    first_encoder_ns: int | None | _FromRun = _FROM_RUN,
) -> Interventions:
    """Parameter changes (with the sample they took effect at), resets, restarts.

    The flags are ``run``'s status flags unless given (a long log's, gathered over
    every window). A controller start that no flag marks (a log that began late, or
    predates the flag) is taken to be at the first logged encoder sample,
    ``first_encoder_ns`` (default ``run``'s; ``None``: no such fallback).
    """
    starts: list[dict[str, object]] = []
    changes: dict[int, dict[str, object]] = {}
    for event in run.parameter_events:
        if event.node != run.node_name(node):
            continue
        if event.new_parameters:
            starts.append(dict(event.new_parameters))
        if event.changed_parameters:
            k = sample_index(event.stamp_ns, sample_rate_hz)
            changes.setdefault(k, {}).update(event.changed_parameters)
    at = (
        status_flags(run.series.get(STATUS))
        if flags is None
        else {name: frozenset(flags.get(name, ())) for name in STATUS_FLAGS}
    )
    if isinstance(first_encoder_ns, _FromRun):
        encoder = run.series.get(ENCODER)
        first_encoder_ns = int(encoder.stamp_ns[0]) if encoder else None
    started = at["controller_started"]
    if not started and first_encoder_ns is not None:
        # The controller is taken to have seen every logged encoder sample.
        started = frozenset([sample_index(first_encoder_ns, sample_rate_hz)])
    return Interventions(
        starts=starts or [run.parameters(node)],
        changes=changes,
        started_at=started,
        estimates_reset_at=at["estimates_reset"],
        fault_reset_at=at["fault_reset"],
        watchdog_at=at["watchdog_expired"],
    )


def controller_params_of(run: LoggedRun, values: Mapping[str, object]) -> ControllerParams:
    try:
        return controller_params_from_values(known_values(CONTROLLER_SCHEMA, values))
    except ConfigError as exc:
        raise LogError(
            f"log {str(run.path)!r}: recorded controller parameters are invalid: {exc}"
        ) from None


WINDOW_MESSAGES = 400_000
"""A long log is read a window of about this many messages at a time (50 000 samples
of the eight per-sample topics: about 120 MB of it in memory at once). Up to three
windows' worth, a log is read whole (measured: 300 bytes of memory per message)."""


class WindowedLog:
    """A log a window of log time at a time, in time order (``analyze``, ``check``,
    ``compare``, ``replay`` of a long log). Each window is a :class:`LoggedRun` of
    the messages logged in it, whose ``parameter_events`` are every record up to its
    end; :attr:`summary` is the log as a whole once every window was read (counts,
    parameter records, how it ended; no series). Messages are paired by stamp within
    a window, and a message is logged at its stamp, so what pairs whole pairs here
    (a sample whose stamp went back lands in the window of the time it came)."""

    def __init__(self, path: str | Path, reader: McapReader, windows: Sequence[tuple[int, int]]):
        self.path = Path(path)
        self.reader = reader
        self.windows = list(windows)
        self.summary: LoggedRun | None = None
        self.decoded: dict[str, int] = {}

    @staticmethod
    def open(
        path: str | Path, reader: McapReader, window_messages: int | None = None
    ) -> WindowedLog | None:
        """The windows of a long log; None when it is read whole (small, or not whole).
        ``window_messages``: default WINDOW_MESSAGES."""
        window_messages = window_messages or WINDOW_MESSAGES
        windows = reader_windows(reader, window_messages, whole_messages=3 * window_messages)
        if windows is None or len(windows) < 2:
            return None
        return WindowedLog(path, reader, windows)

    def __iter__(self) -> Iterator[LoggedRun]:
        for window in self.windows:
            part = read_log(self.path, window=window, reader=self.reader)
            if self.summary is None:
                self.summary = replace(
                    part,
                    series={},
                    counts=dict(part.counts),
                    topics=dict(part.topics),
                    parameter_events=list(part.parameter_events),
                )
            else:
                summary = self.summary
                for topic, count in part.counts.items():
                    summary.counts[topic] = summary.counts.get(topic, 0) + count
                summary.topics.update(part.topics)
                summary.parameter_events += part.parameter_events
                summary.undecodable_parameter_events += part.undecodable_parameter_events
                part.parameter_events = summary.parameter_events  # every change up to here
            for topic, series in part.series.items():
                self.decoded[topic] = self.decoded.get(topic, 0) + len(series)
            yield part

    def head(self) -> LoggedRun:
        """The log's records without its messages (its parameters, as every window
        has them), read before any window."""
        start = self.windows[0][0]
        return read_log(self.path, window=(start, start), reader=self.reader)

    def whole(self) -> LoggedRun:
        """The log as a whole, checked to be one of ours (after every window)."""
        assert self.summary is not None, "read every window first"
        check_ours(self.summary, self.decoded)
        return self.summary

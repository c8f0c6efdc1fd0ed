"""From a log to its run: recognising our logs, the scenario they record, what
happened between samples, and whether the log is the whole run."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, LogError
from ..io.mcap_log import JointStateSeries, LoggedRun, read_log
from ..io.topics import COMMAND, ENCODER, ESTIMATES, STATE, STATUS, TYPES, sample_index
from ..params.config import Scenario
from ..params.schema import CONTROLLER_SCHEMA, STAGE_SCHEMA, ParamSpec, spec_by_name
from ..params.values import (
    ControllerParams,
    check_consistent,
    controller_params_from_values,
    stage_params_from_values,
)


def open_run(path: str | Path, *, allow_damage: bool = False) -> LoggedRun:
    """Read a log and check that it is one of ours, with a clear error if not.
    A damaged log is refused (:class:`DamagedLog`) unless ``allow_damage``; then
    its damaged parts are left out and ``damage`` names them."""
    run = read_log(path, allow_damage=allow_damage)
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
        if topic in run.series and not len(run.series[topic]):
            raise LogError(
                f"{str(path)!r}: none of the {run.counts[topic]} messages on "
                f"{topic} decodes as a JointState"
            )
    return run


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


def _flagged(status: JointStateSeries, name: str) -> frozenset[int]:
    if name not in status.names:  # a log from before the flag existed
        return frozenset()
    ks = status.column("sample_index")[status.column(name) > 0.5]
    return frozenset(int(k) for k in np.rint(ks).astype(np.int64).tolist())


def logged_interventions(
    run: LoggedRun, *, sample_rate_hz: float, node: str = "controller"
) -> Interventions:
    """Parameter changes (with the sample they took effect at), resets, restarts."""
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
    status = run.joint_states(STATUS)
    started = _flagged(status, "controller_started")
    encoder = run.series.get(ENCODER)
    if not started and encoder is not None and len(encoder):
        # No start in the log (it began late, or predates the flag): the controller
        # is taken to have seen every logged encoder sample.
        started = frozenset([sample_index(int(encoder.stamp_ns[0]), sample_rate_hz)])
    return Interventions(
        starts=starts or [run.parameters(node)],
        changes=changes,
        started_at=started,
        estimates_reset_at=_flagged(status, "estimates_reset"),
        fault_reset_at=_flagged(status, "fault_reset"),
        watchdog_at=_flagged(status, "watchdog_expired"),
    )


def controller_params_of(run: LoggedRun, values: Mapping[str, object]) -> ControllerParams:
    try:
        return controller_params_from_values(known_values(CONTROLLER_SCHEMA, values))
    except ConfigError as exc:
        raise LogError(
            f"log {str(run.path)!r}: recorded controller parameters are invalid: {exc}"
        ) from None

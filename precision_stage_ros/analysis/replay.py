"""Re-running the controller on a log, and what-if runs from it."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..io.mcap_log import LoggedRun
from ..io.topics import COMMAND, ENCODER, ESTIMATES
from ..model.safety import SupervisedController
from ..params.config import Scenario
from ..params.values import (
    ControllerParams,
    StageParams,
    check_consistent,
    controller_params_from_values,
    stage_params_from_values,
)
from .logs import (
    Interventions,
    WindowedLog,
    controller_params_of,
    logged_interventions,
    logged_scenario,
)
from .result import Analysis
from .signals import pair_by_stamp


@dataclass(frozen=True, kw_only=True)
class ReplayResult:
    samples: int
    max_command_difference_n: float
    max_estimate_difference: float
    controller_starts: int = 1
    parameter_changes: int = 0
    resets: int = 0


class Replayer:
    """The control law re-run on a log's encoder samples, a window at a time in time
    order (the whole log as one window: :func:`replay_controller`)."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.ctrl: SupervisedController | None = None
        self.values: dict[str, object] = {}
        self.begun: set[int] = set()
        self.seen: set[int] = set()
        self.newest = -1
        self.resets = self.changes = 0
        self.samples = 0
        self.max_du = 0.0
        self.max_dtheta = 0.0
        self.starts_seen = False

    def add(self, run: LoggedRun, *, last_command_ns: int | None = None) -> None:
        """One window: its encoder samples stepped, the answers compared with the
        logged commands and estimates of the same stamps. ``last_command_ns``: the
        whole log's last command (samples after it cannot be compared; default all)."""
        encoder = run.series.get(ENCODER)
        if encoder is None or not len(encoder):
            return
        rate = self.scenario.controller.sample_rate_hz
        # Only a flagged start is a start after the first window: the fallback for a
        # log without the flag is its first encoder sample, once.
        if self.starts_seen:
            events = logged_interventions(run, sample_rate_hz=rate, first_encoder_ns=None)
        else:
            events = logged_interventions(run, sample_rate_hz=rate)
        self.starts_seen = True
        stop = encoder.stamp_ns.size
        if last_command_ns is not None:
            stop = int(np.searchsorted(encoder.stamp_ns, last_command_ns, side="right"))
        ks = np.rint(encoder.stamp_ns[:stop] * rate / 1e9).astype(np.int64).tolist()
        forces = np.full(stop, math.nan)
        thetas = np.full((stop, self.scenario.controller.estimate_count), math.nan)
        unreadable_before = Counter(encoder.undecodable)
        for i, (k, q) in enumerate(zip(ks, encoder.position[:stop, 0].tolist())):
            if k in events.started_at and k not in self.begun:
                self.begun.add(k)
                # The n-th start's parameters (counted over every window); a restarted
                # process without a record of its own read the same params file as the first.
                nth = len(self.begun) - 1
                self.values = dict(events.starts[nth if nth < len(events.starts) else 0])
                self.ctrl = SupervisedController(controller_params_of(run, self.values))
            ctrl = self.ctrl
            if ctrl is None:
                continue  # no controller was running yet
            for _ in range(unreadable_before[i]):
                ctrl.reject_unreadable()
            if k not in self.seen:  # a duplicated sample follows what preceded its first copy
                self._saw(k)
                self._between(ctrl, k, events, run)
            forces[i] = ctrl.step(k, q).output.force_n
            thetas[i] = ctrl.controller.estimates
        self._compare(run, encoder.stamp_ns[:stop], forces, thetas)

    SEEN_SAMPLES = 100_000
    """How far back a duplicate is looked for: the samples seen, of the last 10 s at
    10 kHz (a set of every sample of a 10-minute run held 350 MB)."""

    def _saw(self, k: int) -> None:
        self.seen.add(k)
        if k > self.newest:
            self.newest = k
        if len(self.seen) > 2 * self.SEEN_SAMPLES:
            oldest = self.newest - self.SEEN_SAMPLES
            self.seen = {s for s in self.seen if s > oldest}

    def _between(
        self, ctrl: SupervisedController, k: int, events: Interventions, run: LoggedRun
    ) -> None:
        """What happened before sample k, in the node's order."""
        if k in events.watchdog_at:
            ctrl.watchdog_expired()
        if k in events.fault_reset_at:
            ctrl.reset_fault()
            self.resets += 1
        if k in events.estimates_reset_at:
            ctrl.controller.reset_estimates()
            self.resets += 1
        change = events.changes.get(k)
        if change is not None:
            self.values.update(change)
            ctrl.configure(controller_params_of(run, self.values))
            self.changes += 1

    def _compare(
        self, run: LoggedRun, asked: np.ndarray, forces: np.ndarray, thetas: np.ndarray
    ) -> None:
        command = run.series.get(COMMAND)
        if command is not None and len(command):
            replayed, logged = pair_by_stamp(asked, command.stamp_ns)
            du = np.abs(forces[replayed] - command.effort[logged, 0])
            self.samples += int(replayed.size)
            if du.size:
                self.max_du = max(self.max_du, float(du.max()))
        estimates = run.series.get(ESTIMATES)
        if estimates is not None and len(estimates):
            replayed_e, logged_e = pair_by_stamp(asked, estimates.stamp_ns)
            dth = np.abs(thetas[replayed_e] - estimates.position[logged_e])
            if dth.size:
                self.max_dtheta = max(self.max_dtheta, float(dth.max()))

    def result(self) -> ReplayResult:
        return ReplayResult(
            samples=self.samples,
            max_command_difference_n=self.max_du,
            max_estimate_difference=self.max_dtheta,
            controller_starts=len(self.begun),
            parameter_changes=self.changes,
            resets=self.resets,
        )


def replay_controller(run: LoggedRun) -> ReplayResult:
    """Re-run the control law on the logged encoder samples, with the logged parameters.

    The law steps through every encoder sample, as the controller did, with what
    happened between samples applied before the sample it preceded, in the node's
    order: the watchdog, a fault reset, an estimate reset, parameter changes; a
    controller restarted mid-run is a fresh law from its first answered sample,
    with its own start parameters; a message on the encoder topic that does not
    decode is the fault it was to the controller. Its output is compared with the
    logged command and estimates of the same stamp, wherever the log holds them
    (``samples`` counts those comparisons).
    """
    run.joint_states(ENCODER)  # a log without them is an error, named
    command = run.joint_states(COMMAND)
    run.joint_states(ESTIMATES)
    if not len(command):
        return ReplayResult(samples=0, max_command_difference_n=0.0, max_estimate_difference=0.0)
    replayer = Replayer(logged_scenario(run))
    # Encoder samples after the last answered one cannot be compared with anything.
    replayer.add(run, last_command_ns=int(command.stamp_ns.max()))
    return replayer.result()


def replay_windows(log: WindowedLog) -> ReplayResult:
    """:func:`replay_controller` of a long log, a window at a time."""
    replayer: Replayer | None = None
    for part in log:
        if replayer is None:
            replayer = Replayer(logged_scenario(part))
        replayer.add(part)
    log.whole()
    assert replayer is not None
    return replayer.result()


def replay_and_analyze_windows(
    log: WindowedLog, settling_time_s: float
) -> tuple[ReplayResult, Analysis]:
    """:func:`replay_windows` and :func:`.report.analyze_windows` of a long log in
    one pass over its windows (``replay --set``: the replay, and the logged figures
    the what-if is scored against)."""
    from .report import analyze_windows

    replayers: list[Replayer] = []

    def replay_part(part: LoggedRun) -> None:
        if not replayers:
            replayers.append(Replayer(logged_scenario(part)))
        replayers[0].add(part)

    analysis = analyze_windows(log, settling_time_s=settling_time_s, each=replay_part)
    return replayers[0].result(), analysis


def what_if(run: LoggedRun, overrides: Mapping[str, Mapping[str, object]]) -> Scenario:
    """The logged scenario with overrides, checked like a params file."""
    base = logged_scenario(run)
    from ..params.values import as_values

    stage_values = {**as_values(base.stage), **overrides.get("stage", {})}
    controller_values = {**as_values(base.controller), **overrides.get("controller", {})}
    stage: StageParams = stage_params_from_values(stage_values)
    controller: ControllerParams = controller_params_from_values(controller_values)
    check_consistent(stage, controller)
    return Scenario(stage=stage, controller=controller, source=f"{run.path} with overrides")

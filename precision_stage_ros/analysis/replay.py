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
from .logs import controller_params_of, logged_interventions, logged_scenario
from .signals import pair_by_stamp


@dataclass(frozen=True, kw_only=True)
class ReplayResult:
    samples: int
    max_command_difference_n: float
    max_estimate_difference: float
    controller_starts: int = 1
    parameter_changes: int = 0
    resets: int = 0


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
    scenario = logged_scenario(run)
    encoder = run.joint_states(ENCODER)
    command = run.joint_states(COMMAND)
    estimates = run.joint_states(ESTIMATES)
    if not len(command):
        return ReplayResult(samples=0, max_command_difference_n=0.0, max_estimate_difference=0.0)
    rate = scenario.controller.sample_rate_hz
    events = logged_interventions(run, sample_rate_hz=rate)
    # Encoder samples after the last answered one cannot be compared with anything.
    n = int(np.searchsorted(encoder.stamp_ns, command.stamp_ns.max(), side="right"))
    ks = np.rint(encoder.stamp_ns[:n] * rate / 1e9).astype(np.int64).tolist()
    forces = np.full(n, math.nan)
    thetas = np.full((n, scenario.controller.estimate_count), math.nan)
    ctrl: SupervisedController | None = None
    values: dict[str, object] = {}
    starts = iter(events.starts)
    begun: set[int] = set()
    seen: set[int] = set()
    resets = changes = 0
    unreadable_before = Counter(encoder.undecodable)
    for i, (k, q) in enumerate(zip(ks, encoder.position[:n, 0].tolist())):
        if k in events.started_at and k not in begun:
            begun.add(k)
            # A restarted process reads the same params file as the first.
            values = dict(next(starts, events.starts[0]))
            ctrl = SupervisedController(controller_params_of(run, values))
        if ctrl is None:
            continue  # no controller was running yet
        for _ in range(unreadable_before[i]):
            ctrl.reject_unreadable()
        if k not in seen:  # a duplicated sample follows what preceded its first copy
            seen.add(k)
            if k in events.watchdog_at:
                ctrl.watchdog_expired()
            if k in events.fault_reset_at:
                ctrl.reset_fault()
                resets += 1
            if k in events.estimates_reset_at:
                ctrl.controller.reset_estimates()
                resets += 1
            change = events.changes.get(k)
            if change is not None:
                values.update(change)
                ctrl.configure(controller_params_of(run, values))
                changes += 1
        forces[i] = ctrl.step(k, q).output.force_n
        thetas[i] = ctrl.controller.estimates
    asked = encoder.stamp_ns[:n]
    replayed, logged = pair_by_stamp(asked, command.stamp_ns)
    du = np.abs(forces[replayed] - command.effort[logged, 0])
    replayed_e, logged_e = pair_by_stamp(asked, estimates.stamp_ns)
    dth = np.abs(thetas[replayed_e] - estimates.position[logged_e])
    return ReplayResult(
        samples=int(replayed.size),
        max_command_difference_n=float(du.max()) if du.size else 0.0,
        max_estimate_difference=float(dth.max()) if dth.size else 0.0,
        controller_starts=len(begun),
        parameter_changes=changes,
        resets=resets,
    )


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

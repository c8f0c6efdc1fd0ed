"""The ROS-free closed loop: stage, encoder and controller, sample by sample.

The step order is the lock-step protocol's: the stage measures sample k, the
controller answers with u_k, and only then does the plant integrate to k+1.
The ROS pipeline runs the very same objects, split across processes.
"""

from __future__ import annotations

from array import array
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..model.encoder import Encoder, encoder_arguments
from ..model.metrics import DEFAULT_SETTLING_TIME_S, TrackingMetrics, tracking_metrics
from ..model.plant import Plant
from ..model.safety import SupervisedController
from ..params.values import ControllerParams, StageParams, check_consistent
from .loop import NeedsSupervision, compile_closed_loop


def make_encoder(stage: StageParams) -> Encoder:
    return Encoder(**encoder_arguments(stage))


@dataclass(frozen=True, kw_only=True)
class SimulationTrace:
    """Per-sample signals of one run (arrays of length ``samples``)."""

    time_s: np.ndarray
    reference_m: np.ndarray
    measured_position_m: np.ndarray
    true_position_m: np.ndarray
    """True position at t_k, when the sample was measured."""
    true_velocity_m_per_s: np.ndarray
    error_m: np.ndarray
    force_n: np.ndarray
    unsaturated_force_n: np.ndarray
    sliding_error_m_per_s: np.ndarray
    velocity_estimate_m_per_s: np.ndarray
    saturated: np.ndarray
    adaptation_active: np.ndarray
    estimates: np.ndarray | None
    """θ̂ after each sample, shape (samples, n), when recorded."""
    estimate_names: tuple[str, ...]
    final_estimates: tuple[float, ...]

    def metrics(self, settling_time_s: float = DEFAULT_SETTLING_TIME_S) -> TrackingMetrics:
        return tracking_metrics(
            time_s=self.time_s,
            error_m=self.error_m,
            force_n=self.force_n,
            saturated=self.saturated,
            settling_time_s=settling_time_s,
        )


def simulate(
    stage: StageParams,
    controller_params: ControllerParams,
    *,
    record_estimates: bool = False,
    fast: bool = True,
) -> SimulationTrace:
    """Run the closed loop for ``stage.samples`` samples.

    By default the loop runs as one generated function (:mod:`fastloop`),
    bit-identical to the objects; a sample that needs the safety supervisor
    sends the run back to the objects, from the start.
    """
    check_consistent(stage, controller_params)
    if fast:
        cols = _Columns(stage.samples, record_estimates)
        try:
            final = compile_closed_loop(stage, controller_params)(*cols.arrays())
        except (NeedsSupervision, ValueError, OverflowError):
            pass
        else:
            return cols.trace(controller_params, final)
    return _simulate_objects(stage, controller_params, record_estimates)


class _Columns:
    """The per-sample recording buffers of one run."""

    def __init__(self, n: int, record_estimates: bool):
        self.n = n
        self.cols = {
            name: array("d", bytes(8 * n))
            for name in ("time", "ref", "meas", "x", "v", "e", "u", "uraw", "s", "vhat")
        }
        self.sat = bytearray(n)
        self.act = bytearray(n)
        self.est: list[list[float]] | None = [] if record_estimates else None

    def arrays(self) -> tuple[Any, ...]:
        c = self.cols
        return (
            c["time"],
            c["ref"],
            c["meas"],
            c["x"],
            c["v"],
            c["e"],
            c["u"],
            c["uraw"],
            c["s"],
            c["vhat"],
            self.sat,
            self.act,
            self.est,
        )

    def trace(self, params: ControllerParams, final: Sequence[float]) -> SimulationTrace:
        c = self.cols
        return SimulationTrace(
            time_s=np.frombuffer(c["time"]),
            reference_m=np.frombuffer(c["ref"]),
            measured_position_m=np.frombuffer(c["meas"]),
            true_position_m=np.frombuffer(c["x"]),
            true_velocity_m_per_s=np.frombuffer(c["v"]),
            error_m=np.frombuffer(c["e"]),
            force_n=np.frombuffer(c["u"]),
            unsaturated_force_n=np.frombuffer(c["uraw"]),
            sliding_error_m_per_s=np.frombuffer(c["s"]),
            velocity_estimate_m_per_s=np.frombuffer(c["vhat"]),
            saturated=np.frombuffer(bytes(self.sat), dtype=np.uint8).astype(bool),
            adaptation_active=np.frombuffer(bytes(self.act), dtype=np.uint8).astype(bool),
            estimates=None
            if self.est is None
            else np.array(self.est, dtype=float).reshape(self.n, -1),
            estimate_names=params.estimate_names,
            final_estimates=tuple(final),
        )


def _simulate_objects(
    stage: StageParams, controller_params: ControllerParams, record_estimates: bool
) -> SimulationTrace:
    """The loop over the objects the nodes run: the reference for :mod:`fastloop`."""
    plant = Plant(stage)
    encoder = make_encoder(stage)
    # The same supervision as the controller node, so both runs agree even when
    # a scenario produces an implausible sample.
    supervised = SupervisedController(controller_params)
    controller = supervised.controller
    dt = stage.dt_s
    cols = _Columns(stage.samples, record_estimates)
    (time_c, ref_c, meas_c, x_c, v_c, e_c, u_c, uraw_c, s_c, vhat_c, sat, act, est) = cols.arrays()
    measure, step_controller, step_plant = encoder.measure, supervised.step, plant.step
    for k in range(stage.samples):
        t = k * dt
        x = plant.position_m
        q_m = measure(x, t)
        u, u_raw, e, s, q_d, v_hat, saturated, adapted = step_controller(k, q_m).output
        time_c[k] = t
        x_c[k] = x
        v_c[k] = plant.velocity_m_per_s
        meas_c[k] = q_m
        ref_c[k] = q_d
        e_c[k] = e
        u_c[k] = u
        uraw_c[k] = u_raw
        s_c[k] = s
        vhat_c[k] = v_hat
        sat[k] = saturated
        act[k] = adapted
        if est is not None:
            est.append(controller.estimates)
        step_plant(u, t, dt)
    return cols.trace(controller_params, controller.estimates)

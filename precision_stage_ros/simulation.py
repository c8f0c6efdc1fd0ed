"""The ROS-free closed loop: stage, encoder and controller, sample by sample.

The step order is the lock-step protocol's: the stage measures sample k, the
controller answers with u_k, and only then does the plant integrate to k+1.
The ROS pipeline runs the very same objects, split across processes.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass

import numpy as np

from .safety import SupervisedController
from .encoder import Encoder
from .metrics import DEFAULT_SETTLING_TIME_S, TrackingMetrics, tracking_metrics
from .params import ControllerParams, StageParams, check_consistent
from .plant import Plant


def make_encoder(stage: StageParams) -> Encoder:
    return Encoder(
        resolution_m=stage.encoder_resolution_m,
        noise_sin_amplitudes_m=stage.noise_sin_amplitudes_m,
        noise_sin_frequencies_hz=stage.noise_sin_frequencies_hz,
        noise_cos_amplitudes_m=stage.noise_cos_amplitudes_m,
        noise_cos_frequencies_hz=stage.noise_cos_frequencies_hz,
    )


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
        return tracking_metrics(time_s=self.time_s, error_m=self.error_m,
                                force_n=self.force_n, saturated=self.saturated,
                                settling_time_s=settling_time_s)


def simulate(stage: StageParams, controller_params: ControllerParams, *,
             record_estimates: bool = False) -> SimulationTrace:
    """Run the closed loop for ``stage.samples`` samples."""
    check_consistent(stage, controller_params)
    plant = Plant(stage)
    encoder = make_encoder(stage)
    # The same supervision as the controller node, so both runs agree even when
    # a scenario produces an implausible sample.
    supervised = SupervisedController(controller_params)
    controller = supervised.controller
    n = stage.samples
    dt = stage.dt_s
    cols = {name: array("d", bytes(8 * n)) for name in (
        "time", "ref", "meas", "x", "v", "e", "u", "uraw", "s", "vhat")}
    sat = bytearray(n)
    act = bytearray(n)
    est: list[list[float]] | None = [] if record_estimates else None
    time_c, ref_c, meas_c, x_c, v_c = cols["time"], cols["ref"], cols["meas"], cols["x"], cols["v"]
    e_c, u_c, uraw_c, s_c = cols["e"], cols["u"], cols["uraw"], cols["s"]
    vhat_c = cols["vhat"]
    measure, step_controller, step_plant = encoder.measure, supervised.step, plant.step
    for k in range(n):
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
    return SimulationTrace(
        time_s=np.frombuffer(time_c), reference_m=np.frombuffer(ref_c),
        measured_position_m=np.frombuffer(meas_c), true_position_m=np.frombuffer(x_c),
        true_velocity_m_per_s=np.frombuffer(v_c), error_m=np.frombuffer(e_c),
        force_n=np.frombuffer(u_c), unsaturated_force_n=np.frombuffer(uraw_c),
        sliding_error_m_per_s=np.frombuffer(s_c),
        velocity_estimate_m_per_s=np.frombuffer(vhat_c),
        saturated=np.frombuffer(bytes(sat), dtype=np.uint8).astype(bool),
        adaptation_active=np.frombuffer(bytes(act), dtype=np.uint8).astype(bool),
        estimates=None if est is None else np.array(est, dtype=float).reshape(n, -1),
        estimate_names=controller_params.estimate_names,
        final_estimates=tuple(controller.estimates),
    )

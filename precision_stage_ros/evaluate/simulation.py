"""The ROS-free closed loop: stage, encoder and controller, sample by sample.

The step order is the lock-step protocol's: the stage measures sample k, the
controller answers with u_k, and only then does the plant integrate to k+1.
The ROS pipeline runs the very same objects, split across processes.
"""

from __future__ import annotations

from array import array
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from ..errors import DivergedError
from ..model.encoder import Encoder, encoder_arguments
from ..model.metrics import DEFAULT_SETTLING_TIME_S, TrackingMetrics, tracking_metrics
from ..model.plant import Plant
from ..model.reference import MultisineReference
from ..model.safety import SupervisedController
from ..params.values import ControllerParams, StageParams, check_consistent
from .loop import NeedsSupervision, compile_closed_loop

if TYPE_CHECKING:
    import numpy as np


def make_encoder(stage: StageParams) -> Encoder:
    return Encoder(**encoder_arguments(stage))


class _Signal:
    """A per-sample signal of a :class:`SimulationTrace`, as a numpy array on first use."""

    def __init__(self, column: str, doc: str = ""):
        self.column = column
        self.__doc__ = doc

    def __get__(self, trace: SimulationTrace, owner: type | None = None) -> np.ndarray:
        return trace.as_numpy(self.column)


class SimulationTrace:
    """Per-sample signals of one run (each ``samples`` long).

    Held as the loop wrote them (``array('d')`` columns and byte flags) and turned
    into numpy arrays only when a signal is asked for: a ``simulate`` that only
    prints its figures (``metrics`` and ``final_estimates``) never imports numpy,
    which is about a quarter of that command's time.
    """

    time_s = _Signal("time")
    reference_m = _Signal("ref")
    measured_position_m = _Signal("meas")
    true_position_m = _Signal("x", "True position at t_k, when the sample was measured.")
    true_velocity_m_per_s = _Signal("v")
    error_m = _Signal("e")
    force_n = _Signal("u")
    unsaturated_force_n = _Signal("uraw")
    sliding_error_m_per_s = _Signal("s")
    velocity_estimate_m_per_s = _Signal("vhat")
    saturated = _Signal("sat")
    adaptation_active = _Signal("act")
    excitation_n = _Signal("d", "d, included in force_n (0 without an excitation).")
    SIGNALS: tuple[str, ...] = ()
    """The names of the per-sample signals above (estimates aside)."""

    def __init__(
        self,
        columns: dict[str, Any],
        estimates: list[list[float]] | None,
        estimate_names: tuple[str, ...],
        final_estimates: tuple[float, ...],
    ):
        self.columns = columns
        """The loop's buffers: ``array('d')`` per signal, ``bytearray`` per flag."""
        self._estimates = estimates
        self.estimate_names = estimate_names
        self.final_estimates = final_estimates
        self._numpy: dict[str, np.ndarray] = {}

    def as_numpy(self, column: str) -> np.ndarray:
        if column not in self._numpy:
            import numpy as np

            raw = self.columns[column]
            if isinstance(raw, bytearray):
                self._numpy[column] = np.frombuffer(bytes(raw), dtype=np.uint8).astype(bool)
            else:
                self._numpy[column] = np.frombuffer(raw)
        return self._numpy[column]

    @property
    def estimates(self) -> np.ndarray | None:
        """θ̂ after each sample, shape (samples, n), when recorded."""
        if self._estimates is None:
            return None
        if "estimates" not in self._numpy:
            import numpy as np

            n = len(self.columns["time"])
            self._numpy["estimates"] = np.array(self._estimates, dtype=float).reshape(n, -1)
        return self._numpy["estimates"]

    def metrics(self, settling_time_s: float = DEFAULT_SETTLING_TIME_S) -> TrackingMetrics:
        c = self.columns
        return tracking_metrics(
            time_s=c["time"],
            error_m=c["e"],
            force_n=c["u"],
            saturated=c["sat"],
            settling_time_s=settling_time_s,
        )


SimulationTrace.SIGNALS = tuple(
    name for name, value in vars(SimulationTrace).items() if isinstance(value, _Signal)
)


def true_errors(trace: SimulationTrace, controller: ControllerParams) -> list[float]:
    """x_k − q_d(t_k) for every sample of the run, as ``analyze`` computes it from a
    log: q_d is the reference the controller used where it has one, and q_d(t_k) itself
    where the supervisor rejected the sample (the trace, like controller/status, holds
    no reference there). Plain Python: ``simulate`` printing its figures needs no numpy."""
    evaluate = MultisineReference(
        amplitudes_m=controller.reference_amplitudes_m,
        frequencies_hz=controller.reference_frequencies_hz,
        velocity_m_per_s=controller.reference_velocity_m_per_s,
        ramp_start_m=controller.reference_ramp_start_m,
    ).evaluate
    dt_s = controller.dt_s
    out = []
    for k, (x_m, q_d) in enumerate(zip(trace.columns["x"], trace.columns["ref"])):
        if q_d != q_d:  # NaN: rejected
            q_d = evaluate(k * dt_s)[0]
        out.append(x_m - q_d)
    return out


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
            excited = controller_params.excitation != "none"
            extra = (cols.cols["d"],) if excited else ()
            final = compile_closed_loop(stage, controller_params)(*cols.arrays(), *extra)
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
            for name in ("time", "ref", "meas", "x", "v", "e", "u", "uraw", "s", "vhat", "d")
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
        columns: dict[str, Any] = {**self.cols, "sat": self.sat, "act": self.act}
        return SimulationTrace(columns, self.est, params.estimate_names, tuple(final))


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
    d_c = cols.cols["d"]
    measure, step_controller, step_plant = encoder.measure, supervised.step, plant.step
    k = 0
    try:
        for k in range(stage.samples):
            t = k * dt
            x = plant.position_m
            q_m = measure(x, t)
            u, u_raw, e, s, q_d, v_hat, saturated, adapted, d = step_controller(k, q_m).output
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
            d_c[k] = d
            if est is not None:
                est.append(controller.estimates)
            step_plant(u, t, dt)
    except OverflowError as exc:
        # A state that left the floats (|x| past 1e308: an unstable loop) cannot be
        # quantised by the encoder; said as what it is, not as a traceback.
        raise DivergedError(
            f"the simulated run diverged at sample {k} (t = {k * dt:.6g} s): {exc}; the "
            "closed loop is unstable with these parameters"
        ) from None
    return cols.trace(controller_params, controller.estimates)

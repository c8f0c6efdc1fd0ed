"""A recorded run as the bench for a controller: its answers against the logged ones.

``precision-stage play LOG --drive controller`` feeds the logged encoder samples to
a running controller in lock-step (:mod:`precision_stage_ros.ros.driver`) and
hands what came back to :func:`compare_answers`. ROS-free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LogError
from ..io.files import open_output
from ..io.mcap_log import JointStateSeries, LoggedRun
from ..io.topics import COMMAND, ESTIMATES, STATUS
from ..model.metrics import DEFAULT_SETTLING_TIME_S, tracking_metrics
from .json_fields import own_fields
from .logs import logged_scenario
from .signals import pair_by_stamp


@dataclass(frozen=True, kw_only=True)
class Answers:
    """What a controller answered, one row per sample, in the order driven."""

    stamp_ns: np.ndarray
    force_n: np.ndarray
    estimates: np.ndarray
    """θ̂ after each sample, shape (samples, n)."""
    estimate_names: tuple[str, ...]
    error_m: np.ndarray
    saturated: np.ndarray


@dataclass(frozen=True, kw_only=True)
class BenchResult:
    samples: int
    max_command_difference_n: float
    max_command_difference_at_s: float
    rms_command_difference_n: float
    max_estimate_difference: float
    logged_rms_error_um: float
    new_rms_error_um: float
    logged_max_force_n: float
    new_max_force_n: float
    time_s: np.ndarray
    logged_force_n: np.ndarray
    new_force_n: np.ndarray
    estimate_difference: np.ndarray
    estimate_names: tuple[str, ...]

    def as_dict(self) -> dict[str, Any]:
        return {
            **own_fields(
                self,
                "samples",
                "max_command_difference_n",
                "max_command_difference_at_s",
                "rms_command_difference_n",
                "max_estimate_difference",
            ),
            "logged": {
                "rms_error_um": self.logged_rms_error_um,
                "max_force_n": self.logged_max_force_n,
            },
            "new": {"rms_error_um": self.new_rms_error_um, "max_force_n": self.new_max_force_n},
        }

    def lines(self) -> list[str]:
        return [
            f"drove {self.samples} logged samples through the controller: "
            f"max |du| = {self.max_command_difference_n:.3g} N"
            + (f" (at {self.max_command_difference_at_s:.4f} s)" if self.samples else "")
            + f", RMS du = {self.rms_command_difference_n:.3g} N, "
            f"max |d theta| = {self.max_estimate_difference:.3g}",
            f"  open loop, logged: RMS error {self.logged_rms_error_um:8.3f} um, "
            f"max |u| {self.logged_max_force_n:.3f} N",
            f"  open loop, new:    RMS error {self.new_rms_error_um:8.3f} um, "
            f"max |u| {self.new_max_force_n:.3f} N",
        ]


def _rows(series: JointStateSeries, stamps: np.ndarray) -> np.ndarray:
    at_series, at_stamps = pair_by_stamp(series.stamp_ns, stamps)
    out = np.full(stamps.size, -1, dtype=np.int64)
    out[at_stamps] = at_series
    return out


def compare_answers(
    run: LoggedRun, new: Answers, *, settling_time_s: float = DEFAULT_SETTLING_TIME_S
) -> BenchResult:
    """The new controller's answers against the logged ones, sample by sample (by
    stamp). The open-loop figures are those of each controller on the same logged
    samples (the plant did not see the new forces)."""
    dt_s = logged_scenario(run).controller.dt_s
    command, estimates, status = (run.joint_states(t) for t in (COMMAND, ESTIMATES, STATUS))
    if estimates.names != new.estimate_names:
        raise LogError(
            f"the controller estimates {list(new.estimate_names)}, the log "
            f"{list(estimates.names)}: not the same model"
        )
    rows = _rows(command, new.stamp_ns)
    if (rows < 0).any():
        raise LogError(f"{int((rows < 0).sum())} driven samples have no logged command")
    logged_u = command.effort[rows, 0]
    du = new.force_n - logged_u
    est_rows = _rows(estimates, new.stamp_ns)
    dtheta = np.full(new.estimates.shape, math.nan)
    have = est_rows >= 0
    dtheta[have] = new.estimates[have] - estimates.position[est_rows[have]]
    status_rows = _rows(status, new.stamp_ns)
    time_s = (
        (status.column("sample_index")[status_rows] * dt_s) if new.stamp_ns.size else (np.zeros(0))
    )
    logged = tracking_metrics(
        time_s=time_s,
        error_m=status.column("error_m")[status_rows],
        force_n=logged_u,
        saturated=status.column("saturated")[status_rows] > 0.5,
        settling_time_s=settling_time_s,
    )
    fresh = tracking_metrics(
        time_s=time_s,
        error_m=new.error_m,
        force_n=new.force_n,
        saturated=new.saturated,
        settling_time_s=settling_time_s,
    )
    worst = int(np.argmax(np.abs(du))) if du.size else 0
    return BenchResult(
        samples=int(new.stamp_ns.size),
        max_command_difference_n=float(np.max(np.abs(du))) if du.size else 0.0,
        max_command_difference_at_s=float(time_s[worst]) if du.size else 0.0,
        rms_command_difference_n=float(np.sqrt(np.mean(du**2))) if du.size else 0.0,
        max_estimate_difference=float(np.nanmax(np.abs(dtheta))) if dtheta.size else 0.0,
        logged_rms_error_um=logged.rms_error_um,
        new_rms_error_um=fresh.rms_error_um,
        logged_max_force_n=logged.max_force_n,
        new_max_force_n=fresh.max_force_n,
        time_s=time_s,
        logged_force_n=logged_u,
        new_force_n=new.force_n,
        estimate_difference=dtheta,
        estimate_names=new.estimate_names,
    )


def write_bench_csv(path: Path, result: BenchResult) -> None:
    """One row per driven sample: the logged and the new command, and each
    estimate's difference."""
    import csv

    with open_output(path, "CSV") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            ["time_s", "logged_force_n", "new_force_n", "force_difference_n"]
            + [f"d_{name}" for name in result.estimate_names]
        )
        for i in range(result.samples):
            writer.writerow(
                [
                    repr(float(result.time_s[i])),
                    repr(float(result.logged_force_n[i])),
                    repr(float(result.new_force_n[i])),
                    repr(float(result.new_force_n[i] - result.logged_force_n[i])),
                ]
                + [repr(float(v)) for v in result.estimate_difference[i]]
            )

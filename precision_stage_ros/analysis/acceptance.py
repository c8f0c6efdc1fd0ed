"""Acceptance: a run's figures against the limits of an acceptance file.

The figures are the lesson's checklist's: RMS and peak error over the settled
window, the settling time (from when on |e| stays inside a band), the largest
force, the saturation duty, the RMS force over a moving window (the thermal load:
the I²t-equivalent, a motor's continuous force rating is the limit it meets), the
error's amplitude at the named spectral lines (the disturbance, each reference
frequency, and the ripple's first spatial harmonic) and the estimates that end
pinned at a projection bound (a sign the bounds or the model are wrong).

:func:`run_figures` computes them from per-sample arrays, whatever made them: a
log (``check``, ``analyze``) or a batch of simulated scenarios (``sweep``). An
acceptance file (YAML)::

    window_start_s: 0.2        # the RMS and peak window (as --settling-time)
    settling_band_um: 25.0     # the settling time's band
    rms_force_window_s: 0.1    # the RMS force's moving window
    limits:                    # each a largest allowed value
      rms_error_um: 10.0
      line_disturbance_um: 5.0
      pinned_estimates: 0

Every limit is an upper bound; a figure that cannot be computed (NaN: no settled
sample, a ripple the run does not sweep) fails its limit.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..model.metrics import DEFAULT_SETTLING_TIME_S, check_settling_time
from ..params.values import ControllerParams, StageParams
from .accumulate import (
    ErrorMoments,
    LineFit,
    MaxAbs,
    MovingRms,
    RippleFit,
    SettlingTracker,
)

DEFAULT_BAND_UM = 25.0
DEFAULT_RMS_FORCE_WINDOW_S = 0.1


@dataclass(frozen=True, kw_only=True)
class Options:
    """How the figures are measured (the acceptance file's other keys)."""

    window_start_s: float = DEFAULT_SETTLING_TIME_S
    settling_band_um: float = DEFAULT_BAND_UM
    rms_force_window_s: float = DEFAULT_RMS_FORCE_WINDOW_S


FIXED_METRICS = {
    "rms_error_um": "RMS error over the settled window: the true error x - q_d over every "
    "settled sample where the stage's truth is known (a log), else the measured one",
    "peak_error_um": "peak |error| over the settled window (true, as rms_error_um)",
    "measured_rms_error_um": "RMS measured error q_m - q_d over the settled samples the "
    "controller accepted (the reference table's)",
    "measured_peak_error_um": "peak |measured error| over the settled accepted samples",
    "settling_time_s": "time from which |e| stays inside the settling band",
    "max_force_n": "largest |u|",
    "saturation_duty": "share of samples saturated (clip, slew limit or soft start)",
    "rms_force_n": "largest RMS force over the moving window (thermal load)",
    "pinned_estimates": "estimates that end at a projection bound",
}
LINE_PREFIX = "line_"


def line_metric(label: str) -> str:
    """``reference 1`` → ``line_reference_1_um``."""
    return f"{LINE_PREFIX}{label.replace(' ', '_')}_um"


def line_labels(stage: StageParams, ctrl: ControllerParams) -> list[tuple[str, float]]:
    """The named lines of a scenario: (label, frequency in Hz; 0 for the ripple,
    which is a line in space, not in time)."""
    lines = [("disturbance", stage.disturbance_frequency_hz)]
    lines += [(f"reference {i}", f) for i, f in enumerate(ctrl.reference_frequencies_hz, start=1)]
    return lines


def ripple_residual(q_m: np.ndarray, e_m: np.ndarray, pitch_m: float) -> tuple[float, float]:
    """(the first spatial harmonic of e against the encoder's phase over the pitch,
    in m; the pitches the samples sweep): :class:`.accumulate.RippleFit`."""
    fit = RippleFit(pitch_m)
    fit.add(q_m, e_m)
    return fit.amplitude, fit.coverage


def settling_time(time_s: np.ndarray, error_m: np.ndarray, band_m: float) -> float:
    """The first t from which |e| ≤ band for every later sample:
    :class:`.accumulate.SettlingTracker`."""
    tracker = SettlingTracker(band_m)
    tracker.add(time_s, error_m)
    return tracker.result


def moving_rms(force_n: np.ndarray, window: int) -> float:
    """The largest RMS of ``force_n`` over ``window`` consecutive samples (the whole
    run when it is shorter): :class:`.accumulate.MovingRms`."""
    rms = MovingRms(window)
    rms.add(force_n)
    return rms.result


class FigureTotals:
    """The acceptance figures of one run, given a part at a time in time order (the
    whole run as one part for a run that fits in memory): see the module's text."""

    def __init__(
        self, stage: StageParams, ctrl: ControllerParams, options: Options = Options()
    ) -> None:
        check_settling_time(options.window_start_s)
        self.stage, self.ctrl, self.options = stage, ctrl, options
        self.errors = ErrorMoments()
        self.true = ErrorMoments()
        """The true error x − q_d over every settled sample the stage ran (empty where
        the stage's truth is not known)."""
        self.force = MaxAbs()
        self.saturated = 0
        self.samples = 0
        self.settling = SettlingTracker(1e-6 * options.settling_band_um)
        self.rms_force = MovingRms(max(1, round(options.rms_force_window_s * ctrl.sample_rate_hz)))
        self.lines = [(label, LineFit(f_hz)) for label, f_hz in line_labels(stage, ctrl)]
        self.ripple: RippleFit | None = None

    def add(
        self,
        *,
        time_s: np.ndarray,
        error_m: np.ndarray,
        force_n: np.ndarray,
        saturated: np.ndarray,
        measured_m: np.ndarray | None,
    ) -> None:
        # tracking_metrics's selection: settled, and a finite error (rejected samples
        # carry none).
        mask = (time_s >= self.options.window_start_s) & np.isfinite(error_m)
        self.errors.add(error_m[mask])
        self.force.add(force_n)
        self.saturated += int(np.count_nonzero(saturated))
        self.samples += int(np.size(error_m))
        self.settling.add(time_s, error_m)
        self.rms_force.add(force_n)
        t, e = time_s[mask], error_m[mask]
        for _, fit in self.lines:
            fit.add(t, e)
        if measured_m is not None:
            if self.ripple is None:
                self.ripple = RippleFit(self.ctrl.ripple_pitch_m)
            phased = mask & np.isfinite(measured_m)
            self.ripple.add(measured_m[phased], error_m[phased])

    def add_true(self, time_s: np.ndarray, true_error_m: np.ndarray) -> None:
        """The true error x_k − q_d(t_k) of stage samples (all of them, answered or not)."""
        settled = (time_s >= self.options.window_start_s) & np.isfinite(true_error_m)
        self.true.add(true_error_m[settled])

    def figures(self, final_estimates: Sequence[float]) -> dict[str, float]:
        n = self.samples
        # The criteria judge the true error wherever the stage's truth is known: the
        # measured one leaves out what a stalled or rejecting controller never
        # measured (analysis/figures.py); it keeps a name of its own.
        judged = self.true if self.true.count else self.errors
        out: dict[str, float] = {
            "rms_error_um": judged.rms_um,
            "peak_error_um": judged.peak_um,
            "measured_rms_error_um": self.errors.rms_um,
            "measured_peak_error_um": self.errors.peak_um,
            "settling_time_s": self.settling.result,
            "max_force_n": self.force.result,
            "saturation_duty": self.saturated / n if n else math.nan,
            "rms_force_n": self.rms_force.result,
            "pinned_estimates": float(len(pinned_estimates(final_estimates, self.ctrl))),
        }
        for label, fit in self.lines:
            out[line_metric(label)] = 1e6 * fit.amplitude
        if self.ripple is not None:
            out[line_metric("ripple")] = 1e6 * self.ripple.amplitude
        return out


def run_figures(
    *,
    time_s: np.ndarray,
    error_m: np.ndarray,
    force_n: np.ndarray,
    saturated: np.ndarray,
    measured_m: np.ndarray | None,
    final_estimates: Sequence[float],
    stage: StageParams,
    ctrl: ControllerParams,
    options: Options = Options(),
    true_error_m: np.ndarray | None = None,
) -> dict[str, float]:
    """Every acceptance figure of one run, by metric name (see the module's text);
    ``true_error_m``: x_k − q_d(t_k) per sample, where the run's truth is known."""
    totals = FigureTotals(stage, ctrl, options)
    totals.add(
        time_s=time_s, error_m=error_m, force_n=force_n, saturated=saturated, measured_m=measured_m
    )
    if true_error_m is not None:
        totals.add_true(time_s, true_error_m)
    return totals.figures(final_estimates)


def pinned_estimates(final: Sequence[float], ctrl: ControllerParams) -> list[str]:
    """The estimates that end at their lower or upper projection bound."""
    return [
        name
        for name, value, lo, hi in zip(
            ctrl.estimate_names, final, ctrl.lower_bounds, ctrl.upper_bounds
        )
        if value <= lo or value >= hi
    ]


@dataclass(frozen=True)
class Spec:
    """An acceptance file: how to measure, and the limits."""

    options: Options = Options()
    limits: dict[str, float] = field(default_factory=dict)
    source: str = ""


def known_metric(name: str, lines: Sequence[str] | None = None) -> bool:
    if name in FIXED_METRICS:
        return True
    if not (name.startswith(LINE_PREFIX) and name.endswith("_um")):
        return False
    return lines is None or name in lines


def read_spec(path: str | Path) -> Spec:
    """The acceptance file at ``path``; ConfigError naming what is wrong in it."""
    import yaml

    from ..params.config import UniqueKeyLoader

    where = f"acceptance file {str(path)!r}"
    try:
        document = yaml.load(Path(path).read_text(encoding="utf-8"), Loader=UniqueKeyLoader)
    except FileNotFoundError:
        raise ConfigError(f"{where} does not exist") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{where} is not valid YAML{at}: {problem}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where}: {exc}") from None
    if not isinstance(document, dict):
        raise ConfigError(f"{where} is not a mapping (window_start_s, ..., limits)")
    return spec_from_mapping(document, where=where)


def spec_from_mapping(document: Mapping[str, Any], *, where: str) -> Spec:
    option_names = {f.name for f in fields(Options)}
    unknown = set(document) - option_names - {"limits"}
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {sorted(unknown)[0]!r} (one of "
            f"{', '.join(sorted(option_names | {'limits'}))})"
        )
    options = Options(**{k: _number(where, k, document[k]) for k in option_names & set(document)})
    if options.settling_band_um <= 0 or options.rms_force_window_s <= 0:
        raise ConfigError(f"{where}: settling_band_um and rms_force_window_s must be > 0")
    check_settling_time(options.window_start_s)
    limits = document.get("limits")
    if not isinstance(limits, dict) or not limits:
        raise ConfigError(f"{where}: 'limits' must be a mapping of metric: largest value")
    checked: dict[str, float] = {}
    for name, value in limits.items():
        if not known_metric(str(name)):
            raise ConfigError(
                f"{where}: unknown metric {name!r} (one of {', '.join(FIXED_METRICS)}, "
                f"or {LINE_PREFIX}<line>_um: disturbance, reference_1, ..., ripple)"
            )
        checked[str(name)] = _number(where, f"limits.{name}", value)
    return Spec(options=options, limits=checked, source=where)


def _number(where: str, name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where}: {name} must be a finite number, not {value!r}")
    return float(value)


def check_lines_exist(spec: Spec, metrics: Iterable[str]) -> None:
    """A line limit must name a line of the scenario (``line_reference_3_um`` of a
    two-term reference is a mistake in the file, not a pass); ``metrics``: the
    scenario's (a run's figures, or :func:`scenario_metrics`)."""
    known = set(metrics)
    for name in spec.limits:
        if name not in known:
            lines = sorted(k for k in known if k.startswith(LINE_PREFIX))
            raise ConfigError(
                f"{spec.source}: metric {name!r} is not a line of this scenario "
                f"(its lines: {', '.join(lines)})"
            )


def scenario_metrics(stage: StageParams, ctrl: ControllerParams) -> set[str]:
    """The metrics :func:`run_figures` gives for a scenario's runs (with the measured
    position, so the ripple line too), known before any run."""
    lines = {line_metric(label) for label, _ in line_labels(stage, ctrl)}
    return set(FIXED_METRICS) | lines | {line_metric("ripple")}


@dataclass(frozen=True)
class Verdict:
    metric: str
    value: float
    limit: float

    @property
    def passed(self) -> bool:
        return bool(self.value <= self.limit)  # NaN fails


def judge(spec: Spec, figures: Mapping[str, float]) -> list[Verdict]:
    check_lines_exist(spec, figures)
    return [Verdict(name, figures[name], limit) for name, limit in spec.limits.items()]


def format_verdicts(verdicts: Sequence[Verdict], *, title: str) -> str:
    out = [title, f"  {'criterion':<26s} {'value':>12s} {'limit':>12s}  result"]
    for v in verdicts:
        value = "n/a" if math.isnan(v.value) else f"{v.value:12.6g}"
        out.append(
            f"  {v.metric:<26s} {value:>12s} {v.limit:12.6g}  {'PASS' if v.passed else 'FAIL'}"
        )
    failed = sum(not v.passed for v in verdicts)
    out.append(
        "  all criteria pass" if not failed else f"  {failed} of {len(verdicts)} criteria fail"
    )
    return "\n".join(out)

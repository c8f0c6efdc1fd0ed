"""Which estimates did the run identify? (The lesson's §15: "include only uncertainty
terms whose basis functions are physically justified and measurable"; problem 7:
tracking can converge while the estimates do not.)

From the regressor Y_k the law used (rebuilt exactly from the log: the error, v̂ and
the reference's closed-form derivatives at each answered sample), the normalised
information matrix

    N = (1/T) Σ_k Y_k Y_kᵀ / (1 + Y_kᵀ Y_k) dt

over the run, and its least eigenvalue over sliding windows. Per estimate i:

- its **share**: r_i = 1 / (N_ii (N⁻¹)_ii), the part of its regressor's excitation that
  no combination of the others' explains (1: independent; 0: not excited, or
  collinear with the others);
- its **time constants**: c_i = Γ_i r_i N_ii T / k_s, how many of the adaptation's
  own time constants along that direction the run held. Below the loop's bandwidth
  the error dynamics are s ≈ Yᵀθ̃/k_s, so the normalised gradient law gives
  θ̃̇_i ≈ −(Γ_i/k_s) (N θ̃)_i: an error along i falls by e^(−c_i) over the run;
- a Cramér–Rao-style standard deviation the data supports, σ_u √((Σ Y Yᵀ)⁻¹)_ii,
  with σ_u the force noise the encoder's quantisation makes through k_s v̂.

The verdict: **identified** when c_i ≥ 3 (95 % of an initial error gone), **weakly
identified** when 0.5 ≤ c_i < 3, **not identified** below. An estimate at a projection
bound at the end is said so, and an identified one's settling time is the last time
it was more than 2 % from its final value.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

IDENTIFIED_TIME_CONSTANTS = 3.0
WEAK_TIME_CONSTANTS = 0.5
SETTLED_RELATIVE = 0.02
WINDOW_S = 0.5


@dataclass(frozen=True)
class EstimateVerdict:
    name: str
    verdict: str
    """``identified``, ``weakly identified`` or ``not identified``."""
    share: float
    time_constants: float
    crb_std: float
    """The standard deviation the data supports (the estimate's units)."""
    at_bound: str | None = None
    """``lower``/``upper`` when it ends at a projection bound."""
    settled_at_s: float | None = None

    def describe(self) -> str:
        text = (
            f"{self.name}: {self.verdict}; its direction got {100 * self.share:.1f} % of its "
            f"own excitation, {self.time_constants:.3g} adaptation time constants "
            f"(±{self.crb_std:.3g} supported)"
        )
        if self.at_bound:
            text += f"; at its {self.at_bound} projection bound"
        if self.settled_at_s is not None:
            text += f"; settled at {self.settled_at_s:.2f} s"
        return text


@dataclass(frozen=True)
class Identifiability:
    eigenvalues: tuple[float, ...]
    """Of N, ascending."""
    condition_number: float
    least_windowed_eigenvalue: float
    """The least eigenvalue of N over 0.5 s windows (the excitation's worst stretch)."""
    estimates: list[EstimateVerdict] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "eigenvalues": list(self.eigenvalues),
            "condition_number": self.condition_number,
            "least_windowed_eigenvalue": self.least_windowed_eigenvalue,
            "estimates": {
                e.name: {
                    "verdict": e.verdict,
                    "share": e.share,
                    "time_constants": e.time_constants,
                    "crb_std": e.crb_std,
                    "at_bound": e.at_bound,
                    "settled_at_s": e.settled_at_s,
                }
                for e in self.estimates
            },
        }

    def lines(self) -> list[str]:
        return [
            f"identifiability: N's eigenvalues {', '.join(f'{v:.3g}' for v in self.eigenvalues)}"
            f" (condition {self.condition_number:.3g}; least over {WINDOW_S:g} s windows "
            f"{self.least_windowed_eigenvalue:.3g})",
            *(f"  {e.describe()}" for e in self.estimates),
        ]


class InformationSums:
    """The sums N needs, added a window of samples at a time."""

    def __init__(self, size: int, dt_s: float):
        self.dt_s = dt_s
        self.normalised = np.zeros((size, size))
        self.raw = np.zeros((size, size))
        self.samples = 0
        self.window: list[np.ndarray] = []
        self.window_samples = max(1, round(WINDOW_S / dt_s))
        self.least_windowed = math.inf

    def add(self, y: np.ndarray) -> None:
        """Rows of Y (samples × estimates); rows with a NaN (a rejected sample) are left out."""
        y = np.asarray(y, dtype=float)
        y = y[np.all(np.isfinite(y), axis=1)]
        if not len(y):
            return
        weights = 1.0 / (1.0 + np.einsum("ij,ij->i", y, y))
        self.normalised += (y * weights[:, None]).T @ y * self.dt_s
        self.raw += y.T @ y
        self.samples += len(y)
        pending = np.concatenate([*self.window, y]) if self.window else y
        whole = len(pending) // self.window_samples
        for w in range(whole):
            part = pending[w * self.window_samples : (w + 1) * self.window_samples]
            wts = 1.0 / (1.0 + np.einsum("ij,ij->i", part, part))
            n = (part * wts[:, None]).T @ part / len(part)
            self.least_windowed = min(self.least_windowed, float(np.linalg.eigvalsh(n)[0]))
        self.window = [pending[whole * self.window_samples :]]


class EstimateTrack:
    """θ̂(t) kept at every ``stride``-th sample (from 1 ms), for the settling times: at
    most MAX_POINTS rows, the stride doubled (every other row dropped) when full, so a
    long log read a window at a time keeps the same rows as one read whole."""

    MAX_POINTS = 100_000

    def __init__(self, sample_rate_hz: float):
        self.dt_s = 1.0 / sample_rate_hz
        self.stride = max(1, round(1e-3 * sample_rate_hz))
        self.samples: list[int] = []
        self.rows: list[np.ndarray] = []

    def add(self, sample_index: np.ndarray, history: np.ndarray) -> None:
        for k in np.flatnonzero(sample_index % self.stride == 0).tolist():
            if not np.all(np.isfinite(history[k])):
                continue
            self.samples.append(int(sample_index[k]))
            self.rows.append(np.array(history[k], dtype=float))
            if len(self.rows) > self.MAX_POINTS:
                self.stride *= 2
                kept = [i for i, n in enumerate(self.samples) if n % self.stride == 0]
                self.samples = [self.samples[i] for i in kept]
                self.rows = [self.rows[i] for i in kept]

    def history(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(times, θ̂ rows), or None without any."""
        if not self.rows:
            return None
        return np.array(self.samples, dtype=float) * self.dt_s, np.vstack(self.rows)


def assess(
    sums: InformationSums,
    names: Sequence[str],
    gains: Sequence[float],
    ks_n_s_per_m: float,
    noise_force_n: float,
    final: Sequence[float],
    bounds: tuple[Sequence[float], Sequence[float]],
    history: np.ndarray | None = None,
    time_s: np.ndarray | None = None,
) -> Identifiability | None:
    """The verdicts (module docstring); None without samples."""
    if sums.samples == 0:
        return None
    duration = sums.samples * sums.dt_s
    n = sums.normalised / duration
    eigen = np.linalg.eigvalsh(n)
    condition = float(eigen[-1] / eigen[0]) if eigen[0] > 0 else math.inf
    # Inverted as correlation matrices (scaled by their diagonals): the regressors'
    # units differ by 1e7 (q in m against tanh), and unscaled the inverse moved by 1e-6
    # with the order of a sum (a log read in windows against one read whole).
    inverse = _scaled_inverse(n)
    raw_inverse = _scaled_inverse(sums.raw)
    out = []
    for i, name in enumerate(names):
        diag = float(n[i, i])
        share = 0.0 if diag <= 0.0 else min(1.0, 1.0 / (diag * float(inverse[i, i])))
        if not math.isfinite(share) or eigen[0] <= 1e-14 * max(eigen[-1], 1e-300):
            # A rank-deficient N: the direction's share is what the rest leaves of it.
            share = _share_of_deficient(n, i)
        constants = gains[i] * share * diag * duration / ks_n_s_per_m
        if constants >= IDENTIFIED_TIME_CONSTANTS:
            verdict = "identified"
        elif constants >= WEAK_TIME_CONSTANTS:
            verdict = "weakly identified"
        else:
            verdict = "not identified"
        lower, upper = bounds[0][i], bounds[1][i]
        at_bound = "lower" if final[i] <= lower else ("upper" if final[i] >= upper else None)
        settled = None
        if verdict == "identified" and history is not None and time_s is not None:
            settled = _settled_at(history[:, i], time_s, final[i])
        crb = noise_force_n * math.sqrt(max(float(raw_inverse[i, i]), 0.0))
        out.append(EstimateVerdict(name, verdict, share, float(constants), crb, at_bound, settled))
    least = sums.least_windowed if math.isfinite(sums.least_windowed) else float(eigen[0])
    return Identifiability(tuple(float(v) for v in eigen), condition, least, out)


def _scaled_inverse(m: np.ndarray) -> np.ndarray:
    """M⁻¹ (a pseudo-inverse where M is singular) through D^-½ M D^-½."""
    d = np.sqrt(np.clip(np.diag(m), 0.0, None))
    scale = np.where(d > 0, 1.0 / np.where(d > 0, d, 1.0), 0.0)
    r = m * scale[:, None] * scale[None, :]
    inverse = np.asarray(np.linalg.pinv(r, rcond=1e-12, hermitian=True), dtype=float)
    out: np.ndarray = inverse * np.outer(scale, scale)
    return out


def _share_of_deficient(n: np.ndarray, i: int) -> float:
    """1 − R² of regressor i on the others, by least squares on N (robust to rank)."""
    others = [j for j in range(len(n)) if j != i]
    if n[i, i] <= 0.0:
        return 0.0
    a = n[np.ix_(others, others)]
    b = n[others, i]
    coef = np.linalg.lstsq(a, b, rcond=1e-12)[0]
    explained = float(b @ coef)
    return max(0.0, min(1.0, 1.0 - explained / float(n[i, i])))


def _settled_at(history: np.ndarray, time_s: np.ndarray, final: float) -> float | None:
    finite = np.isfinite(history)
    if not finite.any():
        return None
    scale = max(abs(final), 1e-12)
    away = finite & (np.abs(history - final) > SETTLED_RELATIVE * scale)
    if not away.any():
        return float(time_s[finite][0])
    last = int(np.nonzero(away)[0][-1])
    return float(time_s[min(last + 1, len(time_s) - 1)])


def encoder_force_noise_n(resolution_m: float, dt_s: float, alpha: float, ks: float) -> float:
    """The force noise k_s v̂ that the encoder's quantisation makes: a uniform step of
    σ = q/√12 per sample, differentiated (/dt) and low-passed by (1 − α)/(1 − α z⁻¹),
    whose white-noise gain is (1 − α)/√(1 − α²)."""
    sigma_difference = math.sqrt(2.0) * resolution_m / math.sqrt(12.0) / dt_s
    return ks * sigma_difference * (1.0 - alpha) / math.sqrt(1.0 - alpha * alpha)


class LoggedRegressor:
    """Y at a sample, as the law formed it (``model/regressor.py``), from what the log
    and the controller's status hold: the error, v̂ and the reference, with the
    reference's closed-form derivatives at the sample's time (λ as started)."""

    def __init__(self, ctrl: Any):
        from ..model.reference import reference_function
        from ..model.regressor import Regressor

        self.dt_s = ctrl.dt_s
        self.lam = ctrl.lambda_per_s
        self.reference = reference_function(
            ctrl.reference_amplitudes_m,
            ctrl.reference_frequencies_hz,
            ctrl.reference_velocity_m_per_s,
            ctrl.reference_ramp_start_m,
        )
        self.regressor = Regressor(
            ripple_harmonics=ctrl.ripple_harmonics,
            ripple_pitch_m=ctrl.ripple_pitch_m,
            friction_velocity_scale_m_per_s=ctrl.friction_velocity_scale_m_per_s,
        ).evaluate

    def row(self, t_s: float, error_m: float, vhat_m_per_s: float, reference_m: float) -> Any:
        _qd, vd, ad = self.reference(t_s)
        return self.regressor(
            ad - self.lam * (vhat_m_per_s - vd),
            vd - self.lam * error_m,
            error_m + reference_m,
            vhat_m_per_s,
        )


class LiveExcitation:
    """The least eigenvalue of N over the last WINDOW_S of a running loop (for the
    controller's /diagnostics): Y as ``analyze`` rebuilds it (:class:`LoggedRegressor`),
    from every ``every``-th sample (a decimated N is the same excitation measure, at a
    tenth of the cost: about 1 µs a sample)."""

    def __init__(self, ctrl: Any, *, every: int = 10):
        self.every = every
        self.y = LoggedRegressor(ctrl)
        self.rows: list[list[float]] = []
        self.window_rows = max(1, round(WINDOW_S / (ctrl.dt_s * every)))
        self.last_window = math.nan
        self.least = math.inf

    def add(self, k: int, error_m: float, vhat_m_per_s: float, reference_m: float) -> None:
        if k % self.every or not (math.isfinite(error_m) and math.isfinite(vhat_m_per_s)):
            return
        self.rows.append(self.y.row(k * self.y.dt_s, error_m, vhat_m_per_s, reference_m))
        if len(self.rows) >= self.window_rows:
            y = np.array(self.rows)
            weights = 1.0 / (1.0 + np.einsum("ij,ij->i", y, y))
            n = (y * weights[:, None]).T @ y / len(y)
            self.last_window = float(np.linalg.eigvalsh(n)[0])
            self.least = min(self.least, self.last_window)
            self.rows.clear()

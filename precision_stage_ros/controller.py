"""The filtered-error adaptive controller u = θ̂ᵀY − k_s s.

One call of :meth:`AdaptiveController.step` is one sample, in the order of
``benchmark.md``: reference, velocity filter, errors, regressor, force and
clip, then (adaptive mode, unsaturated only) the normalised-gradient update
with σ-leakage and projection onto [lower, upper].

Time enters only as the sample index ``k``; t_k = k·dt. Parameter changes go
through :meth:`configure`, which callers invoke between samples, so a change
always takes effect at a sample boundary.
"""

from __future__ import annotations

from typing import NamedTuple

from .modes import ControlMode
from .params import ControllerParams
from .reference import MultisineReference
from .regressor import Regressor
from .velocity_filter import VelocityFilter, smoothing_factor


class ControlOutput(NamedTuple):
    """What one sample produced."""

    force_n: float
    """The applied force u, after the limit."""
    unsaturated_force_n: float
    """u_raw = θ̂ᵀY − k_s s, before the limit."""
    error_m: float
    """e = q_m − q_d (measured)."""
    sliding_error_m_per_s: float
    """s = ė + λe."""
    reference_m: float
    velocity_estimate_m_per_s: float
    saturated: bool
    adaptation_active: bool
    """True when θ̂ was updated in this sample."""


class AdaptiveController:
    __slots__ = ("params", "estimates", "_reference", "_filter", "_regressor", "_adaptive",
                 "_update_terms", "_dt", "_lambda", "_ks", "_limit", "_sigma")

    def __init__(self, params: ControllerParams):
        self.params = params
        self.estimates: list[float] = list(params.initial_estimates)
        self._filter = VelocityFilter(cutoff_hz=params.velocity_filter_cutoff_hz,
                                      dt_s=params.dt_s)
        self.configure(params)

    def configure(self, params: ControllerParams) -> None:
        """Adopt new parameters; θ̂ and the filter state carry over."""
        if params.estimate_count != len(self.estimates):
            raise ValueError("the number of estimates cannot change at run time")
        self.params = params
        self._reference = MultisineReference(amplitudes_m=params.reference_amplitudes_m,
                                             frequencies_hz=params.reference_frequencies_hz)
        self._regressor = Regressor(
            ripple_harmonics=params.ripple_harmonics, ripple_pitch_m=params.ripple_pitch_m,
            friction_velocity_scale_m_per_s=params.friction_velocity_scale_m_per_s)
        self._filter.alpha = smoothing_factor(params.velocity_filter_cutoff_hz, params.dt_s)
        self._filter.dt_s = params.dt_s
        self._adaptive = params.mode is ControlMode.ADAPTIVE
        # Per-estimate constants of the update, zipped once per configuration.
        self._update_terms = tuple(zip((-g for g in params.adaptation_gains),
                                       params.initial_estimates, params.lower_bounds,
                                       params.upper_bounds))
        self._dt = params.dt_s
        self._lambda = params.lambda_per_s
        self._ks = params.ks_n_s_per_m
        self._limit = params.force_limit_n
        self._sigma = params.leakage_sigma_per_s
        if not self._adaptive:
            self.estimates = list(params.initial_estimates)
        else:
            # Projection holds at all times, also right after the bounds change.
            self.estimates = [min(max(th, lo), hi) for th, lo, hi in
                              zip(self.estimates, params.lower_bounds, params.upper_bounds)]

    def reset_estimates(self) -> None:
        """θ̂ ← θ₀."""
        self.estimates = list(self.params.initial_estimates)

    def step(self, k: int, measured_position_m: float) -> ControlOutput:
        dt = self._dt
        qd, vd, ad = self._reference.evaluate(k * dt)
        v_hat = self._filter.update(measured_position_m)
        lam = self._lambda
        e = measured_position_m - qd
        e_dot = v_hat - vd
        s = e_dot + lam * e
        y = self._regressor.evaluate(ad - lam * e_dot, vd - lam * e, measured_position_m,
                                     v_hat)
        theta = self.estimates
        model = 0.0
        for th_i, y_i in zip(theta, y):
            model += th_i * y_i
        u_raw = model - self._ks * s
        limit = self._limit
        u = -limit if u_raw < -limit else (limit if u_raw > limit else u_raw)
        saturated = not abs(u_raw) <= limit
        adapt = self._adaptive and not saturated
        if adapt:
            energy = 0.0
            for y_i in y:
                energy += y_i * y_i
            norm = 1.0 + energy
            sigma = self._sigma
            updated = []
            for th, y_i, (neg_gain, th0, lo, hi) in zip(theta, y, self._update_terms):
                th = th + dt * (neg_gain * y_i * s / norm - sigma * (th - th0))
                # np.clip(x, lo, hi) == min(max(x, lo), hi)
                updated.append(hi if th > hi else (lo if th < lo else th))
            self.estimates = updated
        return ControlOutput(u, u_raw, e, s, qd, v_hat, saturated, adapt)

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

from ..params.modes import ControlMode
from ..params.values import ControllerParams
from .kernels import make_dot_energy, make_update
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
    __slots__ = ("params", "estimates", "last_force_n", "_reference", "_filter", "_regressor",
                 "_adaptive", "_dot_energy", "_update", "_dt", "_lambda", "_ks", "_limit",
                 "_max_step")

    def __init__(self, params: ControllerParams):
        self.params = params
        self.estimates: list[float] = list(params.initial_estimates)
        self.last_force_n = 0.0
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
        self._dot_energy = make_dot_energy(params.estimate_count)
        self._update = make_update(
            neg_gains=[-g for g in params.adaptation_gains], nominal=params.initial_estimates,
            lower=params.lower_bounds, upper=params.upper_bounds, dt_s=params.dt_s,
            sigma_per_s=params.leakage_sigma_per_s)
        self._dt = params.dt_s
        self._lambda = params.lambda_per_s
        self._ks = params.ks_n_s_per_m
        self._limit = params.force_limit_n
        self._max_step = params.slew_rate_limit_n_per_s * params.dt_s
        if not self._adaptive:
            self.estimates = list(params.initial_estimates)
        else:
            # Projection holds at all times, also right after the bounds change.
            self.estimates = [min(max(th, lo), hi) for th, lo, hi in
                              zip(self.estimates, params.lower_bounds, params.upper_bounds)]

    def reset_estimates(self) -> None:
        """θ̂ ← θ₀."""
        self.estimates = list(self.params.initial_estimates)

    def hold(self, force_n: float) -> None:
        """A sample was not run (rejected, or faulted): ``force_n`` was applied instead.

        The velocity filter starts afresh with the next accepted sample, and the
        slew limit ramps from the force actually applied.
        """
        self.last_force_n = force_n
        self._filter.reprime()

    def step(self, k: int, measured_position_m: float,
             force_scale: float = 1.0) -> ControlOutput:
        """One sample. ``force_scale`` < 1 ramps the applied force in (a soft start);
        the law's force is then not applied, so adaptation freezes."""
        dt = self._dt
        qd, vd, ad = self._reference.evaluate(k * dt)
        v_hat = self._filter.update(measured_position_m)
        lam = self._lambda
        e = measured_position_m - qd
        e_dot = v_hat - vd
        s = e_dot + lam * e
        y = self._regressor.evaluate(ad - lam * e_dot, vd - lam * e, measured_position_m,
                                     v_hat)
        model, energy = self._dot_energy(self.estimates, y)
        u_raw = model - self._ks * s
        limit = self._limit
        u = -limit if u_raw < -limit else (limit if u_raw > limit else u_raw)
        saturated = not abs(u_raw) <= limit
        if force_scale != 1.0:
            u *= force_scale
            saturated = True
        # The slew limit binds on top of the amplitude limit; either way the
        # applied force is not the law's, so adaptation freezes.
        low, high = self.last_force_n - self._max_step, self.last_force_n + self._max_step
        if u < low or u > high:
            u = low if u < low else high
            saturated = True
        self.last_force_n = u
        adapt = self._adaptive and not saturated
        if adapt:
            self.estimates = self._update(self.estimates, y, s, 1.0 + energy)
        return ControlOutput(u, u_raw, e, s, qd, v_hat, saturated, adapt)

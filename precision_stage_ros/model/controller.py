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

from collections.abc import Callable
from typing import Any, NamedTuple

from ..params.modes import ControlMode
from ..params.values import ControllerParams
from . import codegen
from .equations import (
    ERRORS,
    EXCITATION,
    LAW,
    REFERENCE,
    REGRESSOR,
    UPDATE,
    controller_constants,
    reference_sizes,
)
from .velocity_filter import VelocityFilter


def controller_sizes(params: ControllerParams) -> dict[str, int]:
    return {
        **reference_sizes(params.reference_amplitudes_m, params.reference_velocity_m_per_s),
        "harmonics": params.ripple_harmonics,
        "estimates": params.estimate_count,
        "excited": 0 if params.excitation == "none" else 1,
        "dead_zone": 1 if params.adaptation_dead_zone_m_per_s > 0.0 else 0,
    }


def excitation_function(params: ControllerParams) -> Callable[..., Any] | None:
    """``excite(k, u)`` → (u + d_k, d_k) from :data:`.equations.EXCITATION`; None
    without an excitation."""
    sizes = controller_sizes(params)
    if not sizes["excited"]:
        return None
    return codegen.function(
        "excite",
        ("k", "u"),
        [EXCITATION],
        "u, d",
        constants=controller_constants(params),
        sizes=sizes,
    )


def control_function(params: ControllerParams) -> Callable[..., Any]:
    """``control(tc, qm, vhat, theta, last_u, scale)`` → (u, u_raw, e, s, q_d, saturated,
    adapted, θ̂ after the sample): one sample of the law, from its blocks."""
    sizes = controller_sizes(params)
    lines = [
        "def control(tc, qm, vhat, theta, last_u, scale):",
        f"    {codegen.names('th', sizes['estimates'])}, = theta",
    ]
    lines += codegen.indent(codegen.statements([REFERENCE, ERRORS, REGRESSOR, LAW], sizes), 1)
    lines.append("    if adapt:")
    lines += codegen.indent(codegen.statements([UPDATE], sizes), 2)
    lines.append(
        f"    return u, ur, e, s, qd, saturated, adapt, [{codegen.names('th', sizes['estimates'])}]"
    )
    return codegen.compile_function("control", lines, controller_constants(params))


# A NamedTuple made by calling its class runs a Python-level __new__; made from the
# tuple of its fields directly, it is the same object in half the time (measured:
# 0.34 µs against 0.79 µs), and two are made every sample.
make_tuple = tuple.__new__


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
    excitation_n: float = 0.0
    """d, added to the law's force: ``force_n`` = u_c + d (0 without an excitation)."""


class AdaptiveController:
    __slots__ = ("params", "estimates", "last_force_n", "_filter", "_control", "_dt", "_excite")

    def __init__(self, params: ControllerParams):
        self.params = params
        self.estimates: list[float] = list(params.initial_estimates)
        self.last_force_n = 0.0
        self._filter = VelocityFilter(cutoff_hz=params.velocity_filter_cutoff_hz, dt_s=params.dt_s)
        self.configure(params)

    def configure(self, params: ControllerParams) -> None:
        """Adopt new parameters; θ̂ and the filter state carry over."""
        if params.estimate_count != len(self.estimates):
            raise ValueError("the number of estimates cannot change at run time")
        self.params = params
        self._filter.retune(cutoff_hz=params.velocity_filter_cutoff_hz, dt_s=params.dt_s)
        self._control = control_function(params)
        self._excite = excitation_function(params)
        self._dt = params.dt_s
        if params.mode is not ControlMode.ADAPTIVE:
            self.estimates = list(params.initial_estimates)
        else:
            # Projection holds at all times, also right after the bounds change.
            self.estimates = [
                min(max(th, lo), hi)
                for th, lo, hi in zip(self.estimates, params.lower_bounds, params.upper_bounds)
            ]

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

    def step(self, k: int, measured_position_m: float, force_scale: float = 1.0) -> ControlOutput:
        """One sample. ``force_scale`` < 1 ramps the applied force in (a soft start);
        the law's force is then not applied, so adaptation freezes."""
        v_hat = self._filter.update(measured_position_m)
        u, u_raw, e, s, qd, saturated, adapt, estimates = self._control(
            k * self._dt, measured_position_m, v_hat, self.estimates, self.last_force_n, force_scale
        )
        self.last_force_n = u
        self.estimates = estimates
        d = 0.0
        if self._excite is not None:
            u, d = self._excite(k, u)
        return make_tuple(ControlOutput, (u, u_raw, e, s, qd, v_hat, saturated, adapt, d))

"""The simulated single-axis stage.

m q'' + b q' + k q + f_c tanh(q'/v_s) + Σ_j [a_s,j sin(2πjq/p) + a_c,j cos(2πjq/p)]
    = u + d(t),  d(t) = A sin(2π f_d t),

integrated with semi-implicit Euler (v first, then x with the new v).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .params import StageParams


class PlantState(NamedTuple):
    position_m: float
    velocity_m_per_s: float


class Plant:
    __slots__ = ("params", "position_m", "velocity_m_per_s", "_w_dist", "_ripple")

    def __init__(self, params: StageParams):
        self.params = params
        self.position_m = params.initial_position_m
        self.velocity_m_per_s = params.initial_velocity_m_per_s
        self._w_dist = 2.0 * math.pi * params.disturbance_frequency_hz
        two_pi_over_p = 2.0 * math.pi
        self._ripple = tuple(
            (two_pi_over_p * j, params.ripple_pitch_m, sin_n, cos_n)
            for j, (sin_n, cos_n) in enumerate(
                zip(params.ripple_sin_n, params.ripple_cos_n), start=1)
        )

    @property
    def state(self) -> PlantState:
        return PlantState(self.position_m, self.velocity_m_per_s)

    def disturbance_n(self, t_s: float) -> float:
        return self.params.disturbance_amplitude_n * math.sin(self._w_dist * t_s)

    def friction_n(self, position_m: float, velocity_m_per_s: float) -> float:
        p = self.params
        force = p.coulomb_friction_n * math.tanh(
            velocity_m_per_s / p.friction_velocity_scale_m_per_s)
        for w_j, pitch, sin_n, cos_n in self._ripple:
            phase = w_j * position_m / pitch
            force += sin_n * math.sin(phase)
            force += cos_n * math.cos(phase)
        return force

    def step(self, force_n: float, t_s: float, dt_s: float) -> None:
        """Apply ``force_n`` over [t, t + dt)."""
        p = self.params
        x = self.position_m
        v = self.velocity_m_per_s
        acceleration = (
            force_n
            - p.damping_n_s_per_m * v
            - p.stiffness_n_per_m * x
            - self.friction_n(x, v)
            + self.disturbance_n(t_s)
        ) / p.mass_kg
        v += dt_s * acceleration
        self.velocity_m_per_s = v
        self.position_m = x + dt_s * v

"""The simulated single-axis stage.

m q'' + b q' + k q + f_c tanh(q'/v_s) + Σ_j [a_s,j sin(2πjq/p) + a_c,j cos(2πjq/p)]
    = u + d(t),  d(t) = A sin(2π f_d t),

integrated with semi-implicit Euler (v first, then x with the new v).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from ..params.values import StageParams


class PlantState(NamedTuple):
    position_m: float
    velocity_m_per_s: float


class Plant:
    __slots__ = ("params", "position_m", "velocity_m_per_s", "_w_dist", "_ripple",
                 "_constants")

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
        self._constants = (params.damping_n_s_per_m, params.stiffness_n_per_m,
                           params.mass_kg, params.coulomb_friction_n,
                           params.friction_velocity_scale_m_per_s,
                           params.disturbance_amplitude_n)

    @property
    def state(self) -> PlantState:
        return PlantState(self.position_m, self.velocity_m_per_s)

    def disturbance_n(self, t_s: float) -> float:
        return self.params.disturbance_amplitude_n * math.sin(self._w_dist * t_s)

    def friction_n(self, position_m: float, velocity_m_per_s: float) -> float:
        """f_c tanh(v/v_s) + Σ_j [a_s,j sin(2πjx/p) + a_c,j cos(2πjx/p)]."""
        _, _, _, coulomb, v_scale, _ = self._constants
        force = coulomb * math.tanh(velocity_m_per_s / v_scale)
        for w_j, pitch, sin_n, cos_n in self._ripple:
            phase = w_j * position_m / pitch
            force += sin_n * math.sin(phase)
            force += cos_n * math.cos(phase)
        return force

    def step(self, force_n: float, t_s: float, dt_s: float) -> None:
        """Apply ``force_n`` over [t, t + dt)."""
        damping, stiffness, mass, _, _, dist_amplitude = self._constants
        x = self.position_m
        v = self.velocity_m_per_s
        acceleration = (
            force_n
            - damping * v
            - stiffness * x
            - self.friction_n(x, v)
            + dist_amplitude * math.sin(self._w_dist * t_s)
        ) / mass
        v += dt_s * acceleration
        self.velocity_m_per_s = v
        self.position_m = x + dt_s * v

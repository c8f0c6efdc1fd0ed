"""The Slotine–Li regressor Y, linear in the unknown parameters.

Y = [q̈_r, q̇_r, q, tanh(v̂/v_s), sin(2πq/p), cos(2πq/p), …, sin(2πN_h q/p), cos(2πN_h q/p)]

so that θᵀY is the model force for θ = [m, b, k, f_c, a_s,1, a_c,1, …].
"""

from __future__ import annotations

import math


def regressor_size(ripple_harmonics: int) -> int:
    return 4 + 2 * ripple_harmonics


class Regressor:
    __slots__ = ("velocity_scale_m_per_s", "_phase_gains", "ripple_pitch_m")

    def __init__(self, *, ripple_harmonics: int, ripple_pitch_m: float,
                 friction_velocity_scale_m_per_s: float):
        self.velocity_scale_m_per_s = friction_velocity_scale_m_per_s
        self.ripple_pitch_m = ripple_pitch_m
        # (2π·j)·q/p: for j = 1 this is exactly the reference program's 2π·q/p.
        self._phase_gains = tuple(2.0 * math.pi * j for j in range(1, ripple_harmonics + 1))

    def evaluate(self, reference_acceleration: float, reference_velocity: float,
                 position_m: float, velocity_m_per_s: float) -> list[float]:
        y = [reference_acceleration, reference_velocity, position_m,
             math.tanh(velocity_m_per_s / self.velocity_scale_m_per_s)]
        pitch = self.ripple_pitch_m
        for gain in self._phase_gains:
            phase = gain * position_m / pitch
            y.append(math.sin(phase))
            y.append(math.cos(phase))
        return y

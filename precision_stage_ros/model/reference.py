"""The multisine position reference q_d(t) = Σ a_i sin(2π f_i t)."""

from __future__ import annotations

from typing import NamedTuple, Sequence

from .kernels import Multisine, make_multisine


class ReferenceSample(NamedTuple):
    position_m: float
    velocity_m_per_s: float
    acceleration_m_per_s2: float


class MultisineReference:
    """Any number of sine components, with exact first and second derivatives."""

    __slots__ = ("evaluate",)

    def __init__(self, *, amplitudes_m: Sequence[float], frequencies_hz: Sequence[float]):
        if len(amplitudes_m) != len(frequencies_hz):
            raise ValueError("amplitudes_m and frequencies_hz differ in length")
        self.evaluate: Multisine = make_multisine(amplitudes_m, frequencies_hz)
        """t_s ↦ (q_d, q̇_d, q̈_d); see :class:`ReferenceSample` for the names."""

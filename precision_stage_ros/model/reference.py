"""The position reference q_d(t) = Σ a_i sin(2π f_i t) + v t
(:data:`.equations.REFERENCE`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

from . import codegen
from .codegen import MATH
from .equations import REFERENCE, reference_constants, reference_sizes


class ReferenceSample(NamedTuple):
    position_m: float
    velocity_m_per_s: float
    acceleration_m_per_s2: float


def reference_function(
    amplitudes_m: Sequence[float],
    frequencies_hz: Sequence[float],
    velocity_m_per_s: float = 0.0,
    ramp_start_m: float = 0.0,
) -> Callable[..., Any]:
    """t_s ↦ (q_d, q̇_d, q̈_d)."""
    if len(amplitudes_m) != len(frequencies_hz):
        raise ValueError("amplitudes_m and frequencies_hz differ in length")
    return codegen.function(
        "reference",
        ("tc",),
        [REFERENCE],
        "qd, vd, ad",
        constants={
            **MATH,
            **reference_constants(amplitudes_m, frequencies_hz, velocity_m_per_s, ramp_start_m),
        },
        sizes=reference_sizes(amplitudes_m, velocity_m_per_s),
    )


class MultisineReference:
    """Any number of sine components and a ramp, with exact first and second derivatives."""

    __slots__ = ("evaluate",)

    def __init__(
        self,
        *,
        amplitudes_m: Sequence[float],
        frequencies_hz: Sequence[float],
        velocity_m_per_s: float = 0.0,
        ramp_start_m: float = 0.0,
    ):
        self.evaluate = reference_function(
            amplitudes_m, frequencies_hz, velocity_m_per_s, ramp_start_m
        )
        """t_s ↦ (q_d, q̇_d, q̈_d); see :class:`ReferenceSample` for the names."""

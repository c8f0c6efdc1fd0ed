"""The multisine position reference q_d(t) = Σ a_i sin(2π f_i t)."""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence


class ReferenceSample(NamedTuple):
    position_m: float
    velocity_m_per_s: float
    acceleration_m_per_s2: float


class MultisineReference:
    """Any number of sine components, with exact first and second derivatives."""

    __slots__ = ("_components",)

    def __init__(self, *, amplitudes_m: Sequence[float], frequencies_hz: Sequence[float]):
        if len(amplitudes_m) != len(frequencies_hz):
            raise ValueError("amplitudes_m and frequencies_hz differ in length")
        # Products are formed in the same order as the reference program
        # (a·w·cos, -a·w²·sin), which keeps every digit identical.
        self._components = tuple(
            (2.0 * math.pi * f, a, a * (2.0 * math.pi * f),
             -a * (2.0 * math.pi * f) ** 2)
            for a, f in zip(amplitudes_m, frequencies_hz)
        )

    def evaluate(self, t_s: float) -> ReferenceSample:
        sin, cos = math.sin, math.cos
        q = v = a = 0.0
        for w, amp, amp_w, neg_amp_w2 in self._components:
            wt = w * t_s
            s = sin(wt)
            q += amp * s
            v += amp_w * cos(wt)
            a += neg_amp_w2 * s
        return ReferenceSample(q, v, a)

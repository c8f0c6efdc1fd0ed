"""The encoder: deterministic nanometre noise, then quantisation."""

from __future__ import annotations

import math
from typing import Sequence


def quantize(position_m: float, resolution_m: float) -> float:
    """Round to the nearest encoder count, ties to even (as numpy.round does)."""
    return round(position_m / resolution_m) * resolution_m


class Encoder:
    """Measured position = quantize(true position + noise(t))."""

    __slots__ = ("resolution_m", "_sin_terms", "_cos_terms")

    def __init__(self, *, resolution_m: float,
                 noise_sin_amplitudes_m: Sequence[float] = (),
                 noise_sin_frequencies_hz: Sequence[float] = (),
                 noise_cos_amplitudes_m: Sequence[float] = (),
                 noise_cos_frequencies_hz: Sequence[float] = ()):
        self.resolution_m = resolution_m
        self._sin_terms = tuple((a, 2.0 * math.pi * f) for a, f in
                                zip(noise_sin_amplitudes_m, noise_sin_frequencies_hz))
        self._cos_terms = tuple((a, 2.0 * math.pi * f) for a, f in
                                zip(noise_cos_amplitudes_m, noise_cos_frequencies_hz))

    def noise_m(self, t_s: float) -> float:
        sin, cos = math.sin, math.cos
        noise = 0.0
        for amplitude, w in self._sin_terms:
            noise += amplitude * sin(w * t_s)
        for amplitude, w in self._cos_terms:
            noise += amplitude * cos(w * t_s)
        return noise

    def measure(self, true_position_m: float, t_s: float) -> float:
        resolution = self.resolution_m
        return round((true_position_m + self.noise_m(t_s)) / resolution) * resolution

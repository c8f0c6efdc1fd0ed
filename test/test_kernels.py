"""The unrolled kernels equal the plain loops of the reference program, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from precision_stage_ros.model.kernels import make_dot_energy, make_multisine, make_update


@pytest.mark.parametrize("n", [4, 6, 8, 10])
def test_dot_energy_and_update_equal_loops(n):
    rng = np.random.default_rng(n)
    gains = rng.uniform(0, 1e4, n)
    nominal, lower, upper = rng.uniform(-1, 1, n), -np.ones(n), np.ones(n)
    update = make_update(neg_gains=list(-gains), nominal=list(nominal), lower=list(lower),
                         upper=list(upper), dt_s=1e-4, sigma_per_s=0.05)
    dot_energy = make_dot_energy(n)
    for _ in range(200):
        theta = list(rng.uniform(-1, 1, n))
        y = list(rng.standard_normal(n) * 10.0 ** rng.integers(-6, 3, n))
        s = float(rng.standard_normal())
        dot = energy = 0.0
        for t_i, y_i in zip(theta, y):
            dot += t_i * y_i
            energy += y_i * y_i
        assert dot_energy(theta, y) == (dot, energy)
        norm = 1.0 + energy
        expected = [min(max(t + 1e-4 * (-g * y_i * s / norm - 0.05 * (t - c)), lo), hi)
                    for t, y_i, g, c, lo, hi in zip(theta, y, gains, nominal, lower, upper)]
        assert update(theta, y, s, norm) == expected


def test_multisine_matches_the_reference_expressions():
    ref = make_multisine([4e-4, 1.5e-4], [2.0, 5.0])
    w1, w2 = 2.0 * math.pi * 2.0, 2.0 * math.pi * 5.0
    for k in range(0, 20_000, 37):
        t = k * 1e-4
        expected = (4e-4 * math.sin(w1 * t) + 1.5e-4 * math.sin(w2 * t),
                    4e-4 * w1 * math.cos(w1 * t) + 1.5e-4 * w2 * math.cos(w2 * t),
                    -4e-4 * w1**2 * math.sin(w1 * t) - 1.5e-4 * w2**2 * math.sin(w2 * t))
        assert ref(t) == expected


def test_empty_multisine_is_zero():
    assert make_multisine([], [])(0.3) == (0.0, 0.0, 0.0)

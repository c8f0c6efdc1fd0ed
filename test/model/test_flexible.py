"""More than one flexible mode, from first principles: the solved springs make the
free bodies resonate exactly at the modes' frequencies (numpy's eigenvalues of the
mass and stiffness matrices, written here), the simulated stage rings at both (the
spectrum of its impulse response, at either body), the analytic model has both pole
pairs there, and one mode is still the lesson's two-body stage to the bit."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from precision_stage_ros.analysis import linear_model
from precision_stage_ros.errors import ConfigError
from precision_stage_ros.model.flexible import bodies, load_rates, resonances
from precision_stage_ros.model.plant import Plant

# The free stage of the plant's other first-principles tests: no damping, stiffness,
# friction, ripple or disturbance unless a test sets them.
from .test_plant_dynamics import DT_S, stage


def two_modes(f1=250.0, f2=700.0, **overrides):
    return stage(
        flexible_mode_frequency_hz=f1,
        flexible_mode_damping_ratio=0.005,
        flexible_mode_mass_ratio=0.3,
        flexible_modes=[f2, 0.005, 0.08],
        **overrides,
    )


def free_resonances_hz(params) -> list[float]:
    """√ of the non-zero eigenvalues of M⁻¹K for the bodies' masses and springs."""
    body = bodies(params)
    masses = [body.motor_mass_kg] + [load.mass_kg for load in body.loads]
    stiffness = np.zeros((len(masses), len(masses)))
    for i, load in enumerate(body.loads, start=1):
        k = load.spring_n_per_m
        stiffness[0, 0] += k
        stiffness[i, i] += k
        stiffness[0, i] -= k
        stiffness[i, 0] -= k
    eigenvalues = np.sort(np.linalg.eigvals(np.linalg.solve(np.diag(masses), stiffness)).real)
    assert abs(eigenvalues[0]) < 1e-6 * eigenvalues[1]  # the rigid-body mode
    return list(np.sqrt(eigenvalues[1:]) / (2.0 * math.pi))


@pytest.mark.parametrize(
    "f1, more",
    [
        (250.0, [700.0, 0.01, 0.08]),
        (250.0, [400.0, 0.02, 0.2]),  # close, heavy: the pairwise tuning is 8 % off here
        (900.0, [120.0, 0.02, 0.1]),  # the second mode below the first
        (150.0, [600.0, 0.0, 0.05, 2400.0, 0.01, 0.02]),
    ],
)
def test_the_solved_springs_resonate_at_the_modes_frequencies(f1, more):
    params = stage(flexible_mode_frequency_hz=f1, flexible_mode_mass_ratio=0.3, flexible_modes=more)
    wanted = sorted([f1, *more[0::3]])
    assert free_resonances_hz(params) == pytest.approx(wanted, rel=1e-9)


def test_one_mode_is_the_two_body_closed_form():
    params = stage(flexible_mode_frequency_hz=300.0, flexible_mode_mass_ratio=0.25)
    (load,) = bodies(params).loads
    m = params.mass_kg
    mu = 0.75 * m * 0.25 * m / m
    assert load.spring_n_per_m == pytest.approx(mu * (2 * math.pi * 300.0) ** 2, rel=1e-15)
    assert free_resonances_hz(params) == pytest.approx([300.0], rel=1e-12)


def test_random_feasible_sets_are_solved_again():
    """Rates drawn at random give resonances (bisection); solving for those resonances
    gives rates that make them again (numpy's eigenvalues, not the bisection)."""
    rng = random.Random(5)
    for _ in range(200):
        n = rng.choice([2, 3])
        masses = [rng.uniform(0.01, 0.6 / n) for _ in range(n)]
        motor = 1.0 - sum(masses)
        rates = [(2 * math.pi * 10 ** rng.uniform(1.5, 3.5)) ** 2 for _ in range(n)]
        w2 = resonances(motor, masses, rates)
        targets = [0.0] * n
        for rank, i in enumerate(sorted(range(n), key=lambda i: rates[i])):
            targets[i] = w2[rank]
        solved = load_rates(motor, masses, targets)
        k = np.zeros((n + 1, n + 1))
        for i, (m, r) in enumerate(zip(masses, solved), start=1):
            k[0, 0] += m * r
            k[i, i] += m * r
            k[0, i] -= m * r
            k[i, 0] -= m * r
        ev = np.sort(np.linalg.eigvals(np.linalg.solve(np.diag([motor, *masses]), k)).real)
        assert ev[1:] == pytest.approx(sorted(targets), rel=1e-8)


def spectrum_peaks_hz(signal: np.ndarray, count: int, above_hz: float = 30.0) -> list[float]:
    """The ``count`` largest local maxima of the signal's spectrum above ``above_hz``,
    each refined by a parabola through its three bins."""
    padded = np.abs(
        np.fft.rfft((signal - signal.mean()) * np.hanning(signal.size), 8 * signal.size)
    )
    hz = np.fft.rfftfreq(8 * signal.size, DT_S)
    inner = np.arange(1, padded.size - 1)
    peaks = inner[(padded[inner] > padded[inner - 1]) & (padded[inner] >= padded[inner + 1])]
    peaks = peaks[hz[peaks] > above_hz]
    top = sorted(peaks, key=lambda i: padded[i])[-count:]
    out = []
    for i in top:
        a, b, c = np.log(padded[i - 1 : i + 2])
        out.append(hz[i] + 0.5 * (a - c) / (a - 2 * b + c) * (hz[1] - hz[0]))
    return sorted(out)


@pytest.mark.parametrize("location", ["motor", "load"])
def test_the_simulated_stage_rings_at_both_modes(location):
    """The stage's own simulation (the Plant the stage node runs), kicked by one sample
    of force: the body the encoder sees rings at both modes, within 1 %."""
    plant = Plant(two_modes(encoder_location=location))
    velocity = np.empty(20_000)
    for k in range(velocity.size):
        plant.step(1.0 if k == 0 else 0.0, k * DT_S, DT_S)
        velocity[k] = plant.velocity_m_per_s
    found = spectrum_peaks_hz(velocity, 2)
    assert found == pytest.approx([250.0, 700.0], rel=0.01)


def test_the_analytic_model_has_both_pole_pairs():
    params = two_modes(damping_n_s_per_m=18.0, stiffness_n_per_m=250.0)
    poles = np.asarray(linear_model.flexible_plant(params).poles())
    s = np.log(poles.astype(complex)) / DT_S
    lightly_damped = sorted(
        abs(p) / (2 * math.pi) for p in s if p.imag > 0 and -p.real < 0.05 * abs(p)
    )
    assert lightly_damped == pytest.approx([250.0, 700.0], rel=0.01)


@pytest.mark.parametrize(
    "more, message",
    [
        ([700.0, 0.01], "not a whole number"),
        ([5000.0, 0.01, 0.1], "below the Nyquist"),
        ([-10.0, 0.01, 0.1], "above 0"),
        ([700.0, -0.1, 0.1], "damping ratio"),
        ([700.0, 0.01, 0.0], "mass ratio"),
        ([250.0, 0.01, 0.1], "not distinct"),
        ([700.0, 0.01, 0.75], "sum to"),
    ],
)
def test_bad_modes_are_refused_with_the_value(more, message):
    with pytest.raises(ConfigError, match=message):
        stage(flexible_mode_frequency_hz=250.0, flexible_mode_mass_ratio=0.3, flexible_modes=more)


def test_modes_no_springs_can_give_are_refused_when_the_plant_is_made():
    """250 and 260 Hz, 4 % apart, with two loads of 30 % each: no springs found (with
    both loads' rates Λ equal, such bodies resonate at Λ and 2.5 Λ, a factor 1.6 apart
    in frequency)."""
    params = stage(
        flexible_mode_frequency_hz=250.0,
        flexible_mode_mass_ratio=0.3,
        flexible_modes=[260.0, 0.01, 0.3],
    )
    with pytest.raises(ConfigError, match=r"found no springs .*\[250.0, 260.0\] Hz"):
        Plant(params)

"""The plant beyond the rigid body, checked from first principles: a flexible mode
rings at the frequency its parameter names, the current loop is 3 dB down at its
bandwidth, a delay shifts the force by exactly its samples, and momentum is kept."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from precision_stage_ros.errors import ConfigError
from precision_stage_ros.model.linear import expm, zero_order_hold
from precision_stage_ros.model.plant import Plant
from precision_stage_ros.params.config import load_scenario

DT_S = 1e-4
# A free stage: no damping, stiffness, friction, ripple or disturbance, so that
# what moves is only what the test puts in.
FREE = {
    "damping_n_s_per_m": 0.0,
    "stiffness_n_per_m": 0.0,
    "coulomb_friction_n": 0.0,
    "ripple_sin_n": [],
    "ripple_cos_n": [],
    "disturbance_amplitude_n": 0.0,
}


def stage(**overrides):
    return load_scenario(overrides={"stage": {**FREE, **overrides}}).stage


def free_response(plant: Plant, samples: int, impulse_n: float = 1.0) -> np.ndarray:
    """The bodies (x, v, x_load, v_load) after a one-sample force, per sample."""
    out = np.empty((samples, 4))
    for k in range(samples):
        plant.step(impulse_n if k == 0 else 0.0, k * DT_S, DT_S)
        out[k] = plant.bodies
    return out


@pytest.mark.parametrize("frequency_hz", [150.0, 800.0, 3000.0])
def test_a_flexible_mode_rings_at_its_coupled_resonance(frequency_hz):
    zeta, ratio = 0.01, 0.3
    plant = Plant(
        stage(
            flexible_mode_frequency_hz=frequency_hz,
            flexible_mode_damping_ratio=zeta,
            flexible_mode_mass_ratio=ratio,
        )
    )
    bodies = free_response(plant, 4000)
    # The spring's stretch r = x − x_load; without forces on it after the impulse it
    # obeys r_(k+1) = 2ρ cos θ r_k − ρ² r_(k−1): a least-squares fit of those two
    # coefficients gives the ringing's frequency θ/(2π dt) and decay ρ per sample.
    r = bodies[:, 0] - bodies[:, 2]
    (a1, a2), *_ = np.linalg.lstsq(np.column_stack([r[1:-1], r[:-2]]), r[2:], rcond=None)
    rho = math.sqrt(-a2)
    ringing_hz = math.acos(a1 / (2.0 * rho)) / (2.0 * math.pi * DT_S)
    damped_hz = frequency_hz * math.sqrt(1.0 - zeta**2)
    assert ringing_hz == pytest.approx(damped_hz, rel=0.01)
    assert -math.log(rho) / (2.0 * math.pi * frequency_hz * DT_S) == pytest.approx(zeta, rel=0.01)
    # Stiff (3 kHz is ω·dt = 1.9, where explicit Euler would be unstable) and still
    # bounded: the exact discretisation only decays.
    assert np.all(np.abs(r[2000:]) <= np.abs(r[:2000]).max())


def test_the_two_bodies_keep_the_momentum_the_force_gave_them():
    plant = Plant(stage(flexible_mode_frequency_hz=500.0, flexible_mode_mass_ratio=0.4))
    bodies = free_response(plant, 3000, impulse_n=2.0)
    mass = load_scenario().stage.mass_kg
    momentum = 0.6 * mass * bodies[:, 1] + 0.4 * mass * bodies[:, 3]
    # One sample of 2 N is an impulse of 2 N × dt, and nothing else acts.
    np.testing.assert_allclose(momentum, 2.0 * DT_S, rtol=1e-9)


def test_without_a_flexible_mode_there_is_one_body():
    plant = Plant(stage())
    bodies = free_response(plant, 10)
    assert np.array_equal(bodies[:, :2], bodies[:, 2:])


def sine_response(plant: Plant, frequency_hz: float, periods: int) -> tuple[complex, np.ndarray]:
    """The applied force's phasor against the command's, over the last half of the run."""
    samples = int(round(periods / (frequency_hz * DT_S)))
    k = np.arange(samples)
    phase = 2.0 * math.pi * frequency_hz * DT_S * k
    applied = np.empty(samples)
    for i in range(samples):
        plant.step(math.sin(phase[i]), i * DT_S, DT_S)
        applied[i] = plant.applied_force_n
    half = slice(samples // 2, samples)
    basis = np.column_stack([np.sin(phase[half]), np.cos(phase[half])])
    (s, c), *_ = np.linalg.lstsq(basis, applied[half], rcond=None)
    return complex(s, c), applied  # s sin + c cos = |H| sin(· + ∠H)


@pytest.mark.parametrize("bandwidth_hz", [100.0, 500.0])
def test_the_current_loop_is_3_db_down_at_its_bandwidth(bandwidth_hz):
    plant = Plant(stage(current_loop_bandwidth_hz=bandwidth_hz))
    response, _ = sine_response(plant, bandwidth_hz, periods=40)
    gain_db = 20.0 * math.log10(abs(response))
    # A first-order lag: 1/√2 at its bandwidth (−2.97 dB at a twentieth of the
    # sample rate, the sampled lag's own small departure from the continuous one).
    assert gain_db == pytest.approx(20.0 * math.log10(math.sqrt(0.5)), abs=0.05)
    # Its phase: −45°, less half a sample to first order in ω·dt (the force of sample
    # k already responds to the command of sample k; a continuous lag behind a hold
    # would not): −43.2° at 100 Hz, −36.5° at 500 Hz.
    half_sample_deg = 180.0 * bandwidth_hz * DT_S
    assert math.degrees(np.angle(response)) == pytest.approx(-45.0 + half_sample_deg, abs=0.6)


@pytest.mark.parametrize("delay", [1, 3])
def test_a_delay_shifts_the_applied_force_by_exactly_its_samples(delay):
    rng = random.Random(7)
    commands = [rng.uniform(-2.0, 2.0) for _ in range(200)]
    delayed, direct = Plant(stage(actuator_delay_samples=delay)), Plant(stage())
    applied, x_delayed, x_direct = [], [], []
    shifted = [0.0] * delay + commands[:-delay]
    for k, (u, u_shifted) in enumerate(zip(commands, shifted)):
        delayed.step(u, k * DT_S, DT_S)
        direct.step(u_shifted, k * DT_S, DT_S)
        applied.append(delayed.applied_force_n)
        x_delayed.append(delayed.position_m)
        x_direct.append(direct.position_m)
    assert applied == shifted  # exactly: the same numbers, n samples later
    assert x_delayed == x_direct  # and the stage moves as if commanded that way


@pytest.mark.parametrize("location", ["motor", "load"])
def test_the_encoder_sees_the_body_it_is_on(location):
    plant = Plant(stage(flexible_mode_frequency_hz=200.0, encoder_location=location))
    for k in range(50):
        plant.step(1.0, k * DT_S, DT_S)
    x, v, x_load, v_load = plant.bodies
    assert x != x_load  # the spring is stretched: the bodies are apart
    expected = (x, v) if location == "motor" else (x_load, v_load)
    assert (plant.position_m, plant.velocity_m_per_s) == expected


def test_the_matrix_exponential_from_first_principles():
    for angle in (0.1, 1.0, 3.0, 10.0):
        e = expm([[0.0, -angle], [angle, 0.0]])  # a rotation by the angle
        assert e[0][0] == pytest.approx(math.cos(angle), abs=1e-14)
        assert e[1][0] == pytest.approx(math.sin(angle), abs=1e-14)
    # A mass under a held force over dt: x gains F dt²/2m, v gains F dt/m.
    phi, gamma = zero_order_hold([[0.0, 1.0], [0.0, 0.0]], [0.0, 2.0], 1e-3)
    assert phi == [[1.0, 1e-3], [0.0, 1.0]]
    assert gamma == pytest.approx([1e-6, 2e-3], rel=1e-15)


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        ({"flexible_mode_mass_ratio": 0.0}, "flexible_mode_mass_ratio: value 0.0 must be > 0"),
        ({"flexible_mode_mass_ratio": 1.0}, "flexible_mode_mass_ratio: value 1.0 must be < 1"),
        ({"flexible_mode_frequency_hz": 5000.0}, "not below the Nyquist frequency (5000 Hz"),
        ({"current_loop_bandwidth_hz": 6000.0}, "current_loop_bandwidth_hz: value 6000.0"),
        ({"actuator_delay_samples": -1}, "actuator_delay_samples: value -1 must be >= 0"),
        ({"encoder_location": "table"}, "encoder_location"),
    ],
)
def test_a_plant_that_cannot_be_is_refused_with_the_value(overrides, needle):
    with pytest.raises(ConfigError, match=None) as info:
        stage(**overrides)
    assert needle in str(info.value)

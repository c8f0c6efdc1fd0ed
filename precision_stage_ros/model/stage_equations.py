"""The stage's and the encoder's equations, each written once: the actuator, the
forces, the motion of the rigid body or of the motor and load bodies, the state at
t = 0, and the encoder with its noise (see :mod:`.equations` for how a block reads).

The symbols' values come from the parameters through :func:`plant_constants` and
:func:`encoder_constants`; the sizes through ``plant_sizes`` and ``encoder_sizes``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from math import cos, sin, tanh

from ..params.values import StageParams
from .codegen import TWO_PI, Block, Matrix, Vector, total
from .flexible import flexible_matrices

# -- the stage ----------------------------------------------------------------


def actuator(
    u: float,
    delay_line: tuple[float, ...],
    lag_force: float,
    *,
    delayed: int,
    lagged: int,
    lag_beta: float,
    lag_gain: float,
) -> tuple[float, tuple[float, ...], float]:
    if delayed:
        delay_line = delay_line + (u,)
        u = delay_line[0]
        delay_line = delay_line[1:]
    if lagged:
        lag_force = lag_beta * lag_force + lag_gain * u
        u = lag_force
    return u, delay_line, lag_force


ACTUATOR = Block(
    "actuator",
    "the force at the plant: u ← u_(k−n) (delay line of n samples), then "
    "u ← f_k = β f_(k−1) + (1 − β) u (current loop, β = exp(−2π f_cl dt))",
    actuator,
)


def plant_forces(
    x: float,
    v: float,
    *,
    coulomb: float,
    plant_velocity_scale: float,
    ripple: int,
    two_pi_j: Vector,
    plant_pitch: float,
    ripple_sin: Vector,
    ripple_cos: Vector,
) -> float:
    friction = coulomb * tanh(v / plant_velocity_scale)
    for j in range(1, ripple + 1):
        plant_phase = two_pi_j[j] * x / plant_pitch
        friction += ripple_sin[j] * sin(plant_phase)
        friction += ripple_cos[j] * cos(plant_phase)
    return friction


PLANT = Block(
    "plant",
    "m q̈ + b q̇ + k q + f_c tanh(q̇/v_s) + Σ_j [a_s,j sin(2πjq/p) + a_c,j cos(2πjq/p)] "
    "= u + A sin(2π f_d t)",
    plant_forces,
)


def rigid_motion(
    x: float,
    v: float,
    u: float,
    t: float,
    friction: float,
    *,
    mass: float,
    damping: float,
    stiffness: float,
    disturbance_amplitude: float,
    disturbance_w: float,
    dt: float,
) -> tuple[float, float]:
    acceleration = (
        u - damping * v - stiffness * x - friction + disturbance_amplitude * sin(disturbance_w * t)
    ) / mass
    v = v + dt * acceleration
    x = x + dt * v
    return x, v


RIGID_MOTION = Block(
    "rigid body",
    "semi-implicit Euler (v first, then x with the new v), as the reference",
    rigid_motion,
)


def flexible_motion(
    x: float,
    v: float,
    x_load: Vector,
    v_load: Vector,
    body_next: Vector,
    u: float,
    t: float,
    friction: float,
    *,
    disturbance_amplitude: float,
    disturbance_w: float,
    loads: int,
    body_states: int,
    phi: Matrix,
    gamma: Vector,
) -> tuple[float, float, Vector, Vector]:
    w = u - friction + disturbance_amplitude * sin(disturbance_w * t)
    for i in range(body_states):
        body_next[i] = total(
            phi[i][0] * x,
            phi[i][1] * v,
            (phi[i][2 + 2 * b] * x_load[b] for b in range(loads)),
            (phi[i][3 + 2 * b] * v_load[b] for b in range(loads)),
            gamma[i] * w,
        )
    x = body_next[0]
    v = body_next[1]
    for b in range(loads):
        x_load[b] = body_next[2 + 2 * b]
        v_load[b] = body_next[3 + 2 * b]
    return x, v, x_load, v_load


FLEXIBLE_MOTION = Block(
    "flexible modes",
    "the motor body (x, v) and a load body (x_l,i, v_l,i) per mode, k_i (x − x_l,i) "
    "+ c_i (v − v_l,i) between them; the linear part exact over the sample, "
    "z⁺ = Φ z + Γ w for z = [x v x_l,0 v_l,0 …], w = u − friction + A sin(2π f_d t) held over it",
    flexible_motion,
)


def plant_state(
    x_load: Vector,
    v_load: Vector,
    *,
    x0: float,
    v0: float,
    delay_zeros: tuple[float, ...],
    delayed: int,
    lagged: int,
    loads: int,
) -> tuple[tuple[float, ...], float, Vector, Vector]:
    # Only the state of the features that are on exists (their sizes are 0 or 1).
    if delayed:
        delay_line = delay_zeros
    if lagged:
        lag_force = 0.0
    for b in range(loads):
        x_load[b] = x0
        v_load[b] = v0
    return delay_line, lag_force, x_load, v_load


PLANT_STATE = Block(
    "plant state",
    "at t = 0: no command in the delay line, no force in the current loop, the loads at "
    "rest where the motor is",
    plant_state,
)


def plant_blocks(stage: StageParams) -> list[Block]:
    """The plant's blocks in the order of one sample: the actuator, then the forces,
    then the motion of the rigid body or of the bodies."""
    motion = FLEXIBLE_MOTION if stage.mass_modes() else RIGID_MOTION
    return [ACTUATOR, PLANT, motion]


def plant_constants(stage: StageParams) -> dict[str, object]:
    c: dict[str, object] = {
        "mass": stage.mass_kg,
        "damping": stage.damping_n_s_per_m,
        "stiffness": stage.stiffness_n_per_m,
        "coulomb": stage.coulomb_friction_n,
        "plant_velocity_scale": stage.friction_velocity_scale_m_per_s,
        "plant_pitch": stage.ripple_pitch_m,
        "disturbance_amplitude": stage.disturbance_amplitude_n,
        "disturbance_w": TWO_PI * stage.disturbance_frequency_hz,
    }
    for j, (a_s, a_c) in enumerate(zip(stage.ripple_sin_n, stage.ripple_cos_n), start=1):
        c.update({f"two_pi_j_{j}": TWO_PI * j, f"ripple_sin_{j}": a_s, f"ripple_cos_{j}": a_c})
    if stage.actuator_delay_samples:
        c["delay_zeros"] = (0.0,) * stage.actuator_delay_samples
    if stage.current_loop_bandwidth_hz > 0:
        beta = math.exp(-TWO_PI * stage.current_loop_bandwidth_hz * stage.dt_s)
        c.update({"lag_beta": beta, "lag_gain": 1.0 - beta})
    if stage.mass_modes():
        phi, gamma = flexible_matrices(stage)
        for i, (row, g) in enumerate(zip(phi, gamma)):
            c[f"gamma_{i}"] = g
            c.update({f"phi_{i}_{j}": value for j, value in enumerate(row)})
    return c


# -- the encoder --------------------------------------------------------------


def encoder_noise(
    t: float,
    *,
    noise_sin: int,
    noise_sin_a: Vector,
    noise_sin_w: Vector,
    noise_cos: int,
    noise_cos_a: Vector,
    noise_cos_w: Vector,
) -> float:
    noise = total(
        0.0,
        (noise_sin_a[i] * sin(noise_sin_w[i] * t) for i in range(noise_sin)),
        (noise_cos_a[i] * cos(noise_cos_w[i] * t) for i in range(noise_cos)),
    )
    return noise


ENCODER_NOISE = Block(
    "encoder noise", "n(t) = Σ_i a_i sin(2π f_i t) + Σ_i b_i cos(2π g_i t)", encoder_noise
)


def encoder(x: float, noise: float, *, resolution: float) -> float:
    qm = round((x + noise) / resolution) * resolution
    return qm


ENCODER = Block(
    "encoder", "q_m = resolution · round((q + n(t)) / resolution), ties to even", encoder
)


def encoder_constants(
    *,
    resolution_m: float,
    noise_sin_amplitudes_m: Sequence[float],
    noise_sin_frequencies_hz: Sequence[float],
    noise_cos_amplitudes_m: Sequence[float],
    noise_cos_frequencies_hz: Sequence[float],
) -> dict[str, object]:
    c: dict[str, object] = {"resolution": resolution_m}
    for i, (a, f) in enumerate(zip(noise_sin_amplitudes_m, noise_sin_frequencies_hz)):
        c.update({f"noise_sin_a_{i}": a, f"noise_sin_w_{i}": TWO_PI * f})
    for i, (a, f) in enumerate(zip(noise_cos_amplitudes_m, noise_cos_frequencies_hz)):
        c.update({f"noise_cos_a_{i}": a, f"noise_cos_w_{i}": TWO_PI * f})
    return c

"""The model's equations, each written once: the stage, the encoder, the
reference, the velocity filter, the control law and the adaptation update.

Each equation is a plain function (read it as the equation it states, in the
lesson's and ``benchmark.md``'s order within a sample), wrapped in a
:class:`.codegen.Block` with the lesson's form of it. Its parameters are the
symbols it reads: the state, the constants (a :data:`.codegen.Vector` for the
numbered ones, ``th[i]`` for θ̂_i) and the sizes (how many harmonics, reference
terms, noise terms, estimates; a feature that is off has size 0). :mod:`.codegen`
writes the bodies out for a scenario's sizes. The objects the ROS nodes run
(``Plant``, ``Encoder``, ``AdaptiveController``…) call functions written from
these blocks, and the offline closed loop (:mod:`precision_stage_ros.evaluate.loop`)
and the batch kernel (:mod:`precision_stage_ros.evaluate.batch`) are the same
blocks in one function, so all evaluate the same expressions in the same order and
agree bit for bit. A change to an equation is a change here only.

The symbols' values come from the parameters through the ``*_constants``
functions below, written next to the blocks that use them; the sizes through
``plant_sizes``, ``controller_sizes`` and ``encoder_sizes``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from math import cos, sin, tanh

from ..params.modes import ControlMode
from ..params.values import ControllerParams, StageParams
from .codegen import Block, Matrix, Vector, each, total
from .excitation import excitation_table
from .linear import zero_order_hold

TWO_PI = 2.0 * math.pi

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
    x_load: float,
    v_load: float,
    u: float,
    t: float,
    friction: float,
    *,
    disturbance_amplitude: float,
    disturbance_w: float,
    body_states: int,
    phi: Matrix,
    gamma: Vector,
) -> tuple[float, float, float, float]:
    w = u - friction + disturbance_amplitude * sin(disturbance_w * t)
    x, v, x_load, v_load = each(
        phi[i][0] * x + phi[i][1] * v + phi[i][2] * x_load + phi[i][3] * v_load + gamma[i] * w
        for i in range(body_states)
    )
    return x, v, x_load, v_load


FLEXIBLE_MOTION = Block(
    "flexible mode",
    "motor (x, v) and load (x_l, v_l) bodies, k_s (x − x_l) + c_s (v − v_l) between them; "
    "the linear part exact over the sample, [x v x_l v_l]⁺ = Φ [x v x_l v_l] + Γ w, "
    "w = u − friction + A sin(2π f_d t) held over it",
    flexible_motion,
)


def plant_state(
    *,
    x0: float,
    v0: float,
    delay_zeros: tuple[float, ...],
    delayed: int,
    lagged: int,
    flexible: int,
) -> tuple[tuple[float, ...], float, float, float]:
    # Only the state of the features that are on exists (the sizes are 0 or 1).
    if delayed:
        delay_line = delay_zeros
    if lagged:
        lag_force = 0.0
    if flexible:
        x_load = x0
        v_load = v0
    return delay_line, lag_force, x_load, v_load


PLANT_STATE = Block(
    "plant state",
    "at t = 0: no command in the delay line, no force in the current loop, the load at rest "
    "where the motor is",
    plant_state,
)


def plant_blocks(stage: StageParams) -> list[Block]:
    """The plant's blocks in the order of one sample: the actuator, then the forces,
    then the motion of the rigid body or of the two bodies."""
    motion = FLEXIBLE_MOTION if stage.flexible_mode_frequency_hz > 0 else RIGID_MOTION
    return [ACTUATOR, PLANT, motion]


def flexible_matrices(stage: StageParams) -> tuple[list[list[float]], list[float]]:
    """(Φ, Γ) of the two bodies over one sample (:func:`.linear.zero_order_hold`)."""
    total = stage.mass_kg
    m_load = stage.flexible_mode_mass_ratio * total
    m_motor = total - m_load
    mu = m_motor * m_load / total
    w_r = TWO_PI * stage.flexible_mode_frequency_hz
    k_s = mu * w_r**2
    c_s = 2.0 * stage.flexible_mode_damping_ratio * mu * w_r
    b, k = stage.damping_n_s_per_m, stage.stiffness_n_per_m
    a = [
        [0.0, 1.0, 0.0, 0.0],
        [-(k + k_s) / m_motor, -(b + c_s) / m_motor, k_s / m_motor, c_s / m_motor],
        [0.0, 0.0, 0.0, 1.0],
        [k_s / m_load, c_s / m_load, -k_s / m_load, -c_s / m_load],
    ]
    return zero_order_hold(a, [0.0, 1.0 / m_motor, 0.0, 0.0], stage.dt_s)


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
    if stage.flexible_mode_frequency_hz > 0:
        phi, gamma = flexible_matrices(stage)
        for i in range(4):
            c[f"gamma_{i}"] = gamma[i]
            c.update({f"phi_{i}_{j}": phi[i][j] for j in range(4)})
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


# -- the controller -----------------------------------------------------------


def reference(
    tc: float,
    ref_sin: Vector,
    ref_cos: Vector,
    *,
    reference: int,
    ramp: int,
    ref_w: Vector,
    ref_a: Vector,
    ref_aw: Vector,
    ref_naw2: Vector,
    ref_q0: float,
    ref_v: float,
) -> tuple[float, float, float]:
    for i in range(reference):
        ref_sin[i] = sin(ref_w[i] * tc)
        ref_cos[i] = cos(ref_w[i] * tc)
    qd = total(ref_a[i] * ref_sin[i] for i in range(reference))
    vd = total(ref_aw[i] * ref_cos[i] for i in range(reference))
    ad = total(ref_naw2[i] * ref_sin[i] for i in range(reference))
    if ramp:
        qd = qd + (ref_q0 + ref_v * tc)
        vd = vd + ref_v
    return qd, vd, ad


REFERENCE = Block(
    "reference",
    "q_d = Σ_i A_i sin(ω_i t) + (q_0 + v t), q̇_d = Σ_i A_i ω_i cos(ω_i t) + v, "
    "q̈_d = Σ_i −A_i ω_i² sin(ω_i t) (the ramp q_0 + v t only where v ≠ 0)",
    reference,
)


def reference_sizes(amplitudes_m: Sequence[float], velocity_m_per_s: float) -> dict[str, int]:
    return {"reference": len(amplitudes_m), "ramp": 1 if velocity_m_per_s != 0.0 else 0}


def reference_constants(
    amplitudes_m: Sequence[float],
    frequencies_hz: Sequence[float],
    velocity_m_per_s: float = 0.0,
    ramp_start_m: float = 0.0,
) -> dict[str, object]:
    c: dict[str, object] = {"ref_v": velocity_m_per_s, "ref_q0": ramp_start_m}
    for i, (a, f) in enumerate(zip(amplitudes_m, frequencies_hz)):
        w = TWO_PI * f
        # The products keep the reference program's order: a·w·cos and −a·w²·sin.
        c.update(
            {f"ref_w_{i}": w, f"ref_a_{i}": a, f"ref_aw_{i}": a * w, f"ref_naw2_{i}": -a * w**2}
        )
    return c


def velocity_filter(
    vhat: float, qm: float, previous_qm: float, *, alpha: float, cdt: float
) -> float:
    vhat = alpha * vhat + (1.0 - alpha) * ((qm - previous_qm) / cdt)
    return vhat


VELOCITY_FILTER = Block(
    "velocity filter",
    "v̂ ← α v̂ + (1 − α) (q_m − q_m,prev) / dt, α = exp(−2π f_c dt)",
    velocity_filter,
)


def smoothing_factor(cutoff_hz: float, dt_s: float) -> float:
    """α = exp(−2π f_c dt) of the velocity filter."""
    return math.exp(-2.0 * math.pi * cutoff_hz * dt_s)


def errors(
    qm: float, vhat: float, qd: float, vd: float, ad: float, *, lam: float
) -> tuple[float, float, float, float, float]:
    e = qm - qd
    ed = vhat - vd
    s = ed + lam * e
    qr_dd = ad - lam * ed
    qr_d = vd - lam * e
    return e, ed, s, qr_dd, qr_d


ERRORS = Block(
    "errors",
    "e = q_m − q_d, ė = v̂ − q̇_d, s = ė + λ e, q̇_r = q̇_d − λ e, q̈_r = q̈_d − λ ė",
    errors,
)


def regressor(
    qr_dd: float,
    qr_d: float,
    qm: float,
    vhat: float,
    y: Vector,
    *,
    model_velocity_scale: float,
    harmonics: int,
    two_pi_j: Vector,
    model_pitch: float,
) -> Vector:
    y[0] = qr_dd
    y[1] = qr_d
    y[2] = qm
    y[3] = tanh(vhat / model_velocity_scale)
    for j in range(1, harmonics + 1):
        phase = two_pi_j[j] * qm / model_pitch
        y[2 * j + 2] = sin(phase)
        y[2 * j + 3] = cos(phase)
    return y


REGRESSOR = Block(
    "regressor",
    "Y = [q̈_r, q̇_r, q_m, tanh(v̂/v_s), sin(2πq_m/p), cos(2πq_m/p), …, "
    "sin(2πN_h q_m/p), cos(2πN_h q_m/p)]",
    regressor,
)


def law(
    s: float,
    y: Vector,
    th: Vector,
    last_u: float,
    scale: float,
    *,
    estimates: int,
    ks: float,
    limit: float,
    max_step: float,
    adaptive: bool,
    dead_zone: int,
    dead_zone_m_per_s: float,
) -> tuple[float, float, float, bool, bool]:
    model = total(th[i] * y[i] for i in range(estimates))
    energy = total(y[i] * y[i] for i in range(estimates))
    ur = model - ks * s
    u = -limit if ur < -limit else (limit if ur > limit else ur)
    saturated = not abs(ur) <= limit
    # A soft start scales the law's force: it is then not the law's, so no update.
    if scale != 1.0:
        u *= scale
        saturated = True
    low = last_u - max_step
    high = last_u + max_step
    if u < low or u > high:
        u = low if u < low else high
        saturated = True
    adapt = adaptive and not saturated
    # The dead zone (off unless adaptation_dead_zone_m_per_s > 0): no update while
    # |s| is inside it, where noise, not model error, drives s.
    if dead_zone:
        adapt = adapt and abs(s) > dead_zone_m_per_s
    return u, ur, energy, saturated, adapt


LAW = Block(
    "control law",
    "u_raw = θ̂ᵀY − k_s s; u = clip(u_raw, ±u_max), then the slew limit; "
    "adaptation only while neither binds (and |s| is outside the dead zone, if any)",
    law,
)


def update(
    s: float,
    y: Vector,
    th: Vector,
    energy: float,
    *,
    estimates: int,
    cdt: float,
    neg_gain: Vector,
    sigma: float,
    th0: Vector,
    lo: Vector,
    hi: Vector,
) -> Vector:
    norm = 1.0 + energy
    for i in range(estimates):
        new = th[i] + cdt * (neg_gain[i] * y[i] * s / norm - sigma * (th[i] - th0[i]))
        th[i] = hi[i] if new > hi[i] else (lo[i] if new < lo[i] else new)
    return th


UPDATE = Block(
    "adaptation update",
    "θ̂ ← clip(θ̂ + dt (−Γ Y s / (1 + YᵀY) − σ (θ̂ − θ₀)), lower, upper)",
    update,
)


def excitation(
    k: int, u: float, *, excited: int, excitation_table: Sequence[float], excitation_period: int
) -> tuple[float, float]:
    if excited:
        d = excitation_table[k % excitation_period]
        u = u + d
    return u, d


EXCITATION = Block(
    "excitation",
    "u = u_c + d_k at the plant input, d_k = d_(k mod N) from one period of the "
    "multisine (after the law: the slew limit and the update see u_c)",
    excitation,
)


def controller_constants(ctrl: ControllerParams) -> dict[str, object]:
    """Every symbol of the controller's blocks (reference included)."""
    dt_s = ctrl.dt_s
    c: dict[str, object] = {
        **MATH,
        **reference_constants(
            ctrl.reference_amplitudes_m,
            ctrl.reference_frequencies_hz,
            ctrl.reference_velocity_m_per_s,
            ctrl.reference_ramp_start_m,
        ),
        "cdt": dt_s,
        "lam": ctrl.lambda_per_s,
        "ks": ctrl.ks_n_s_per_m,
        "limit": ctrl.force_limit_n,
        "max_step": ctrl.slew_rate_limit_n_per_s * dt_s,
        "adaptive": ctrl.mode is ControlMode.ADAPTIVE,
        "alpha": smoothing_factor(ctrl.velocity_filter_cutoff_hz, dt_s),
        "model_velocity_scale": ctrl.friction_velocity_scale_m_per_s,
        "model_pitch": ctrl.ripple_pitch_m,
        "sigma": ctrl.leakage_sigma_per_s,
        "dead_zone_m_per_s": ctrl.adaptation_dead_zone_m_per_s,
    }
    if ctrl.excitation != "none":
        c["excitation_table"] = excitation_table(ctrl)
        c["excitation_period"] = ctrl.excitation_cycle_samples
    for j in range(1, ctrl.ripple_harmonics + 1):
        c[f"two_pi_j_{j}"] = TWO_PI * j
    for i, (g, th0, lo, hi) in enumerate(
        zip(ctrl.adaptation_gains, ctrl.initial_estimates, ctrl.lower_bounds, ctrl.upper_bounds)
    ):
        # −g · 1.0 is −g to the bit: the default scale leaves the reference as it is.
        neg_gain = -g * ctrl.adaptation_gain_scale
        c.update({f"neg_gain_{i}": neg_gain, f"th0_{i}": th0, f"lo_{i}": lo, f"hi_{i}": hi})
    return c


MATH = {"sin": math.sin, "cos": math.cos, "tanh": math.tanh}
"""The functions the blocks call (``round`` is the builtin: ties to even)."""

"""The model's equations, each written once: the stage, the encoder, the
reference, the velocity filter, the control law and the adaptation update.

Read each block as the equation it states (the lesson's, and
``benchmark.md``'s order within a sample). The statements are plain Python
over named symbols; ``for j in ripple: …`` repeats statements per harmonic and
``Σ⟨i in reference: …⟩`` is a sum written out left to right (see
:mod:`.codegen`). The objects the ROS nodes run (``Plant``, ``Encoder``,
``AdaptiveController``…) call functions written from these blocks, and the
offline closed loop (:mod:`precision_stage_ros.fast.loop`) is the same blocks in
one function, so both evaluate the same expressions in the same order and agree
bit for bit. A change to an equation is a change here only.

The symbols' values come from the parameters through the ``*_constants``
functions below, written next to the blocks that use them; the sizes (how many
harmonics, reference terms, noise terms, estimates) through :func:`sizes`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ..params.modes import ControlMode
from ..params.values import ControllerParams, StageParams
from .codegen import Block
from .excitation import excitation_table
from .linear import zero_order_hold

TWO_PI = 2.0 * math.pi

# -- the stage ----------------------------------------------------------------

ACTUATOR = Block(
    "actuator",
    "the force at the plant: u ← u_(k−n) (delay line of n samples), then "
    "u ← f_k = β f_(k−1) + (1 − β) u (current loop, β = exp(−2π f_cl dt))",
    (
        "for i in delayed: delay_line = delay_line + (u,); u = delay_line[0]; "
        "delay_line = delay_line[1:]",
        "for i in lagged: lag_force = lag_beta * lag_force + lag_gain * u; u = lag_force",
    ),
)

PLANT = Block(
    "plant",
    "m q̈ + b q̇ + k q + f_c tanh(q̇/v_s) + Σ_j [a_s,j sin(2πjq/p) + a_c,j cos(2πjq/p)] "
    "= u + A sin(2π f_d t)",
    (
        "friction = coulomb * tanh(v / plant_velocity_scale)",
        "for j in ripple: plant_phase_{j} = two_pi_j_{j} * x / plant_pitch; "
        "friction += ripple_sin_{j} * sin(plant_phase_{j}); "
        "friction += ripple_cos_{j} * cos(plant_phase_{j})",
    ),
)

RIGID_MOTION = Block(
    "rigid body",
    "semi-implicit Euler (v first, then x with the new v), as the reference",
    (
        "acceleration = (u - damping * v - stiffness * x - friction "
        "+ disturbance_amplitude * sin(disturbance_w * t)) / mass",
        "v = v + dt * acceleration",
        "x = x + dt * v",
    ),
)

FLEXIBLE_MOTION = Block(
    "flexible mode",
    "motor (x, v) and load (x_l, v_l) bodies, k_s (x − x_l) + c_s (v − v_l) between them; "
    "the linear part exact over the sample, [x v x_l v_l]⁺ = Φ [x v x_l v_l] + Γ w, "
    "w = u − friction + A sin(2π f_d t) held over it",
    (
        "w = u - friction + disturbance_amplitude * sin(disturbance_w * t)",
        "x, v, x_load, v_load = (List⟨i in body_states: phi_{i}_0 * x + phi_{i}_1 * v "
        "+ phi_{i}_2 * x_load + phi_{i}_3 * v_load + gamma_{i} * w⟩)",
    ),
)

PLANT_STATE = Block(
    "plant state",
    "at t = 0: no command in the delay line, no force in the current loop, the load at rest "
    "where the motor is",
    (
        "for i in delayed: delay_line = delay_zeros",
        "for i in lagged: lag_force = 0.0",
        "for i in flexible: x_load = x0; v_load = v0",
    ),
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

ENCODER_NOISE = Block(
    "encoder noise",
    "n(t) = Σ_i a_i sin(2π f_i t) + Σ_i b_i cos(2π g_i t)",
    (
        "noise = 0.0 + Σ⟨i in noise_sin: noise_sin_a_{i} * sin(noise_sin_w_{i} * t)⟩"
        " + Σ⟨i in noise_cos: noise_cos_a_{i} * cos(noise_cos_w_{i} * t)⟩",
    ),
)

ENCODER = Block(
    "encoder",
    "q_m = resolution · round((q + n(t)) / resolution), ties to even",
    ("qm = round((x + noise) / resolution) * resolution",),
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

REFERENCE = Block(
    "reference",
    "q_d = Σ_i A_i sin(ω_i t) + (q_0 + v t), q̇_d = Σ_i A_i ω_i cos(ω_i t) + v, "
    "q̈_d = Σ_i −A_i ω_i² sin(ω_i t) (the ramp q_0 + v t only where v ≠ 0)",
    (
        "for i in reference: ref_sin_{i} = sin(ref_w_{i} * tc); ref_cos_{i} = cos(ref_w_{i} * tc)",
        "qd = Σ⟨i in reference: ref_a_{i} * ref_sin_{i}⟩",
        "vd = Σ⟨i in reference: ref_aw_{i} * ref_cos_{i}⟩",
        "ad = Σ⟨i in reference: ref_naw2_{i} * ref_sin_{i}⟩",
        "for i in ramp: qd = qd + (ref_q0 + ref_v * tc); vd = vd + ref_v",
    ),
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


VELOCITY_FILTER = Block(
    "velocity filter",
    "v̂ ← α v̂ + (1 − α) (q_m − q_m,prev) / dt, α = exp(−2π f_c dt)",
    ("vhat = alpha * vhat + (1.0 - alpha) * ((qm - previous_qm) / cdt)",),
)


def smoothing_factor(cutoff_hz: float, dt_s: float) -> float:
    """α = exp(−2π f_c dt) of the velocity filter."""
    return math.exp(-2.0 * math.pi * cutoff_hz * dt_s)


ERRORS = Block(
    "errors",
    "e = q_m − q_d, ė = v̂ − q̇_d, s = ė + λ e, q̇_r = q̇_d − λ e, q̈_r = q̈_d − λ ė",
    (
        "e = qm - qd",
        "ed = vhat - vd",
        "s = ed + lam * e",
        "qr_dd = ad - lam * ed",
        "qr_d = vd - lam * e",
    ),
)

REGRESSOR = Block(
    "regressor",
    "Y = [q̈_r, q̇_r, q_m, tanh(v̂/v_s), sin(2πq_m/p), cos(2πq_m/p), …, "
    "sin(2πN_h q_m/p), cos(2πN_h q_m/p)]",
    (
        "y_0 = qr_dd",
        "y_1 = qr_d",
        "y_2 = qm",
        "y_3 = tanh(vhat / model_velocity_scale)",
        "for j in harmonics: phase_{j} = two_pi_j_{j} * qm / model_pitch; "
        "y_{2*j+2} = sin(phase_{j}); y_{2*j+3} = cos(phase_{j})",
    ),
)

LAW = Block(
    "control law",
    "u_raw = θ̂ᵀY − k_s s; u = clip(u_raw, ±u_max), then the slew limit; "
    "adaptation only while neither binds (and |s| is outside the dead zone, if any)",
    (
        "model = Σ⟨i in estimates: th_{i} * y_{i}⟩",
        "energy = Σ⟨i in estimates: y_{i} * y_{i}⟩",
        "ur = model - ks * s",
        "u = -limit if ur < -limit else (limit if ur > limit else ur)",
        "saturated = not abs(ur) <= limit",
        # A soft start scales the law's force: it is then not the law's, so no update.
        "if scale != 1.0:\n    u *= scale\n    saturated = True",
        "low = last_u - max_step",
        "high = last_u + max_step",
        "if u < low or u > high:\n    u = low if u < low else high\n    saturated = True",
        "adapt = adaptive and not saturated",
        # The dead zone (off unless adaptation_dead_zone_m_per_s > 0): no update while
        # |s| is inside it, where noise, not model error, drives s.
        "for i in dead_zone: adapt = adapt and abs(s) > dead_zone_m_per_s",
    ),
)

UPDATE = Block(
    "adaptation update",
    "θ̂ ← clip(θ̂ + dt (−Γ Y s / (1 + YᵀY) − σ (θ̂ − θ₀)), lower, upper)",
    (
        "norm = 1.0 + energy",
        "for i in estimates: "
        "th_new_{i} = th_{i} + cdt * (neg_gain_{i} * y_{i} * s / norm"
        " - sigma * (th_{i} - th0_{i})); "
        "th_{i} = hi_{i} if th_new_{i} > hi_{i}"
        " else (lo_{i} if th_new_{i} < lo_{i} else th_new_{i})",
    ),
)


EXCITATION = Block(
    "excitation",
    "u = u_c + d_k at the plant input, d_k = d_(k mod N) from one period of the "
    "multisine (after the law: the slew limit and the update see u_c)",
    ("for i in excited: d = excitation_table[k % excitation_period]; u = u + d",),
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

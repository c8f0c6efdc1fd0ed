"""The controller's equations, each written once: the reference, the velocity
filter, the errors, the regressor, the control law, the adaptation update and the
excitation (the stage's and the encoder's are in :mod:`.stage_equations`).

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
functions, written next to the blocks that use them; the sizes through
``plant_sizes``, ``controller_sizes`` and ``encoder_sizes``.
"""

from __future__ import annotations

from collections.abc import Sequence
from math import cos, exp, pi, sin, tanh

from ..params.modes import ControlMode
from ..params.values import ControllerParams
from .codegen import MATH, TWO_PI, Block, Vector, total
from .excitation import excitation_table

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
    return exp(-2.0 * pi * cutoff_hz * dt_s)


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

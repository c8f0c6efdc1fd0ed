"""The offline closed loop written out as one function per scenario.

``simulate`` runs the same objects as the nodes (Encoder, SupervisedController,
Plant). Their method calls and small lists cost about two thirds of the time,
so for the ROS-free run this module writes the whole sample, for the
scenario's numbers of harmonics, reference and noise terms, as straight-line
code with every constant bound in. Each expression is the objects' own, term
for term and in the same order, so the result is bit-for-bit the same
(``test_fastloop.py`` compares every recorded signal).

The supervisor's checks have no fast form: when a sample would be rejected
(non-finite, an implausible jump) or the law yields no finite force, the
kernel gives up (:class:`NeedsSupervision`) and ``simulate`` runs the objects.
"""

from __future__ import annotations

import math
from typing import Any, Callable

from ..model.velocity_filter import smoothing_factor
from ..params.modes import ControlMode
from ..params.values import ControllerParams, StageParams


class NeedsSupervision(Exception):
    """A sample needs the safety supervisor; run the general loop instead."""


def _sum(terms: list[str]) -> str:
    return " + ".join(terms) if terms else "0.0"


def compile_closed_loop(stage: StageParams, ctrl: ControllerParams,
                        ) -> Callable[..., Any]:
    """``run(cols, sat, act, est)``: fills the columns, returns the final θ̂."""
    two_pi = 2.0 * math.pi
    n = ctrl.estimate_count
    c: dict[str, object] = {
        "sin": math.sin, "cos": math.cos, "tanh": math.tanh, "isfinite": math.isfinite,
        "NeedsSupervision": NeedsSupervision,
        "N": stage.samples, "dt": stage.dt_s, "cdt": ctrl.dt_s,
        "res": stage.encoder_resolution_m,
        "alpha": smoothing_factor(ctrl.velocity_filter_cutoff_hz, ctrl.dt_s),
        "lam": ctrl.lambda_per_s, "ks": ctrl.ks_n_s_per_m, "lim": ctrl.force_limit_n,
        "max_step": ctrl.slew_rate_limit_n_per_s * ctrl.dt_s,
        "max_jump": ctrl.max_position_jump_m, "vs_c": ctrl.friction_velocity_scale_m_per_s,
        "p_c": ctrl.ripple_pitch_m, "sigma": ctrl.leakage_sigma_per_s,
        "mass": stage.mass_kg, "damp": stage.damping_n_s_per_m,
        "stiff": stage.stiffness_n_per_m, "fc": stage.coulomb_friction_n,
        "vs_p": stage.friction_velocity_scale_m_per_s, "p_p": stage.ripple_pitch_m,
        "dist_a": stage.disturbance_amplitude_n,
        "dist_w": two_pi * stage.disturbance_frequency_hz,
        "x0": stage.initial_position_m, "v0": stage.initial_velocity_m_per_s,
    }
    L: list[str] = []
    add = L.append
    add("def run(time_c, ref_c, meas_c, x_c, v_c, e_c, u_c, uraw_c, s_c, vhat_c, sat, act, est):")
    add(f"    {', '.join(f't{i}' for i in range(n))}, = ({', '.join(f'th0_{i}' for i in range(n))},)")
    add("    x = x0; v = v0; vhat = 0.0; prev = None; last_u = 0.0")
    add("    for k in range(N):")
    add("        t = k * dt")
    # Encoder: noise = ((0.0 + a sin) + ...) + b cos ..., then round half even.
    noise = ["0.0"]
    for i, (a, f) in enumerate(zip(stage.noise_sin_amplitudes_m, stage.noise_sin_frequencies_hz)):
        c[f"na{i}"], c[f"nw{i}"] = a, two_pi * f
        noise.append(f"na{i} * sin(nw{i} * t)")
    for i, (a, f) in enumerate(zip(stage.noise_cos_amplitudes_m, stage.noise_cos_frequencies_hz)):
        c[f"ma{i}"], c[f"mw{i}"] = a, two_pi * f
        noise.append(f"ma{i} * cos(mw{i} * t)")
    add(f"        qm = round((x + ({' + '.join(noise)})) / res) * res")
    # The supervisor's checks: only plausible samples stay on the fast path.
    add("        if not isfinite(qm) or (prev is not None and not abs(qm - prev) <= max_jump):")
    add("            raise NeedsSupervision(k)")
    # Reference (kernels.make_multisine's expressions), at the controller's t_k.
    add("        tc = k * cdt")
    q, vv, aa = [], [], []
    for i, (amp, f) in enumerate(zip(ctrl.reference_amplitudes_m, ctrl.reference_frequencies_hz)):
        w = two_pi * f
        c.update({f"rw{i}": w, f"ra{i}": amp, f"raw{i}": amp * w, f"rnaw2{i}": -amp * w**2})
        add(f"        rs{i} = sin(rw{i} * tc)")
        add(f"        rc{i} = cos(rw{i} * tc)")
        q.append(f"ra{i} * rs{i}")
        vv.append(f"raw{i} * rc{i}")
        aa.append(f"rnaw2{i} * rs{i}")
    add(f"        qd = {_sum(q)}")
    add(f"        vd = {_sum(vv)}")
    add(f"        ad = {_sum(aa)}")
    # Velocity filter (primed on the first sample).
    add("        if prev is None:")
    add("            prev = qm")
    add("        vhat = alpha * vhat + (1.0 - alpha) * ((qm - prev) / cdt)")
    add("        prev = qm")
    # Errors and regressor.
    add("        e = qm - qd")
    add("        ed = vhat - vd")
    add("        s = ed + lam * e")
    add("        y0 = ad - lam * ed")
    add("        y1 = vd - lam * e")
    add("        y2 = qm")
    add("        y3 = tanh(vhat / vs_c)")
    for j in range(1, ctrl.ripple_harmonics + 1):
        c[f"cg{j}"] = two_pi * j
        add(f"        ph{j} = cg{j} * qm / p_c")
        add(f"        y{2 + 2 * j} = sin(ph{j})")
        add(f"        y{3 + 2 * j} = cos(ph{j})")
    add(f"        model = {_sum([f't{i} * y{i}' for i in range(n)])}")
    add(f"        energy = {_sum([f'y{i} * y{i}' for i in range(n)])}")
    add("        ur = model - ks * s")
    add("        u = -lim if ur < -lim else (lim if ur > lim else ur)")
    add("        saturated = not abs(ur) <= lim")
    add("        low = last_u - max_step")
    add("        high = last_u + max_step")
    add("        if u < low or u > high:")
    add("            u = low if u < low else high")
    add("            saturated = True")
    add("        if not isfinite(u):")
    add("            raise NeedsSupervision(k)")
    add("        last_u = u")
    adaptive = ctrl.mode is ControlMode.ADAPTIVE
    add(f"        adapt = {adaptive!r} and not saturated")
    add("        if adapt:")
    add("            norm = 1.0 + energy")
    for i in range(n):
        c.update({f"g{i}": -ctrl.adaptation_gains[i], f"th0_{i}": ctrl.initial_estimates[i],
                  f"lo{i}": ctrl.lower_bounds[i], f"hi{i}": ctrl.upper_bounds[i]})
        add(f"            n{i} = t{i} + dt_c * (g{i} * y{i} * s / norm - sigma * (t{i} - th0_{i}))")
        add(f"            t{i} = hi{i} if n{i} > hi{i} else (lo{i} if n{i} < lo{i} else n{i})")
    c["dt_c"] = ctrl.dt_s
    # Record sample k, as simulate does.
    add("        time_c[k] = t; x_c[k] = x; v_c[k] = v; meas_c[k] = qm; ref_c[k] = qd")
    add("        e_c[k] = e; u_c[k] = u; uraw_c[k] = ur; s_c[k] = s; vhat_c[k] = vhat")
    add("        sat[k] = saturated; act[k] = adapt")
    add("        if est is not None:")
    add(f"            est.append([{', '.join(f't{i}' for i in range(n))}])")
    # Plant (Plant.step's expressions).
    friction = "fc * tanh(v / vs_p)"
    add(f"        fr = {friction}")
    for j, (a_s, a_c) in enumerate(zip(stage.ripple_sin_n, stage.ripple_cos_n), start=1):
        c.update({f"pg{j}": two_pi * j, f"as{j}": a_s, f"ac{j}": a_c})
        add(f"        pp{j} = pg{j} * x / p_p")
        add(f"        fr += as{j} * sin(pp{j})")
        add(f"        fr += ac{j} * cos(pp{j})")
    add("        acc = (u - damp * v - stiff * x - fr + dist_a * sin(dist_w * t)) / mass")
    add("        v += dt * acc")
    add("        x = x + dt * v")
    add(f"    return [{', '.join(f't{i}' for i in range(n))}]")
    namespace: dict[str, object] = dict(c)
    exec(compile("\n".join(L) + "\n", "<precision_stage_ros.fastloop>", "exec"),  # noqa: S102
         namespace)
    return namespace["run"]  # type: ignore[return-value]

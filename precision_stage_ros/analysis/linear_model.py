"""The loop's analytic sampled model, in python-control transfer functions.

Written from the physics and the law, on purpose not from the simulation's code
(``model/stage_equations.py`` and its Φ): it is what a measured frequency response is
checked against, so it must be able to disagree. It shares only the bodies' masses,
springs and dampers (``model/flexible.py``, whose springs are checked on their own
against numpy's eigenvalues of the bodies). The linear part only: the plant's mass,
damping, stiffness, flexible modes, current loop and delay; the law's
velocity filter and its θ̂ᵀY − k_s s terms in q̈_r, q̇_r and q with the reference at
0. Friction, ripple and their estimates are left out (they have no linear part at
rest; see docs/modelling.md on what a friction compensator does to a measurement).
"""

from __future__ import annotations

import math
from typing import Any

from ..model.flexible import bodies
from ..params.config import Scenario
from ..params.values import ControllerParams, StageParams


def _control() -> Any:
    import control

    return control


def rigid_plant(stage: StageParams) -> Any:
    """The rigid stage as the reference integrates it: semi-implicit Euler, v first,
    v' = v + dt (u − b v − k x)/m, then x' = x + dt v'; y_k = x_k, measured before u_k
    is applied."""
    control = _control()
    dt, m = stage.dt_s, stage.mass_kg
    b, k = stage.damping_n_s_per_m, stage.stiffness_n_per_m
    a_v = 1.0 - dt * b / m
    a = [[1.0 - dt**2 * k / m, dt * a_v], [-dt * k / m, a_v]]
    return control.ss(a, [[dt**2 / m], [dt / m]], [[1.0, 0.0]], [[0.0]], dt)


def flexible_plant(stage: StageParams) -> Any:
    """The motor body and a load body per flexible mode, each load joined to the motor by
    its spring k_i and damper c_i (the bodies' masses, springs and dampers are
    :func:`..model.flexible.bodies`: for one mode k_s = μω_r², c_s = 2ζμω_r,
    μ = m_motor m_load / M; for more, solved so that the free bodies resonate at the
    modes' frequencies), the force on the motor, the input held over each sample (a
    zero-order hold); y = the body the encoder is on (the first load's, if not the motor)."""
    control = _control()
    body = bodies(stage)
    motor, loads = body.motor_mass_kg, body.loads
    b, k = stage.damping_n_s_per_m, stage.stiffness_n_per_m
    n = 2 + 2 * len(loads)
    a = [[0.0] * n for _ in range(n)]
    a[0][1] = 1.0
    a[1][0] = -(k + sum(load.spring_n_per_m for load in loads)) / motor
    a[1][1] = -(b + sum(load.damper_n_s_per_m for load in loads)) / motor
    for i, load in enumerate(loads):
        x_i, v_i, m = 2 + 2 * i, 3 + 2 * i, load.mass_kg
        k_s, c_s = load.spring_n_per_m, load.damper_n_s_per_m
        a[1][x_i], a[1][v_i] = k_s / motor, c_s / motor
        a[x_i][v_i] = 1.0
        a[v_i][0], a[v_i][1], a[v_i][x_i], a[v_i][v_i] = k_s / m, c_s / m, -k_s / m, -c_s / m
    sensed = 0 if stage.encoder_location == "motor" else 2
    c = [[1.0 if j == sensed else 0.0 for j in range(n)]]
    force = [[1.0 / motor if i == 1 else 0.0] for i in range(n)]
    continuous = control.ss(a, force, c, [[0.0]])
    return control.c2d(continuous, stage.dt_s, method="zoh")


def actuator(stage: StageParams) -> Any:
    """The delay line z⁻ⁿ, then the current loop f_k = β f_(k−1) + (1 − β) u_k."""
    control = _control()
    z = control.tf([1.0, 0.0], [1.0], stage.dt_s)
    out = z**-stage.actuator_delay_samples if stage.actuator_delay_samples else 1
    if stage.current_loop_bandwidth_hz > 0:
        beta = math.exp(-2.0 * math.pi * stage.current_loop_bandwidth_hz * stage.dt_s)
        out = out * (1.0 - beta) / (1.0 - beta * z**-1)
    return out


def plant(stage: StageParams) -> Any:
    """P(z), from the force command to the measured position."""
    control = _control()
    body = flexible_plant(stage) if stage.mass_modes() else rigid_plant(stage)
    return control.tf(body) * actuator(stage)


def controller(ctrl: ControllerParams, estimates: tuple[float, ...] | None = None) -> Any:
    """C(z) with u_c = −C y: with q_d = 0, e = y, ė = v̂, s = v̂ + λy, q̇_r = −λy,
    q̈_r = −λv̂, so u_c = m̂(−λv̂) + b̂(−λy) + k̂y − k_s(v̂ + λy)
    = −[(m̂λ + k_s) V(z) − (k̂ − b̂λ − k_sλ)] y, with the velocity filter
    V(z) = (1 − α)(1 − z⁻¹)/dt / (1 − α z⁻¹), α = exp(−2π f_c dt)."""
    control = _control()
    m, b, k = (estimates or ctrl.initial_estimates)[:3]
    lam, ks, dt = ctrl.lambda_per_s, ctrl.ks_n_s_per_m, ctrl.dt_s
    alpha = math.exp(-2.0 * math.pi * ctrl.velocity_filter_cutoff_hz * dt)
    z = control.tf([1.0, 0.0], [1.0], dt)
    velocity = (1.0 - alpha) * (1.0 - z**-1) / dt / (1.0 - alpha * z**-1)
    return (m * lam + ks) * velocity - (k - b * lam - ks * lam)


def loop(scenario: Scenario, estimates: tuple[float, ...] | None = None) -> Any:
    """L(z) = C(z) P(z), the loop gain at the plant input."""
    return controller(scenario.controller, estimates) * plant(scenario.stage)


def frequency_response(system: Any, frequencies_hz: Any, dt_s: float) -> Any:
    """The system at z = e^(j2πf dt), for each frequency."""
    import numpy as np

    return np.array([complex(system(np.exp(2j * math.pi * f * dt_s))) for f in frequencies_hz])

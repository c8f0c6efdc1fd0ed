"""The loop's analytic sampled model, in python-control transfer functions.

Written from the physics and the law, on purpose not from the simulation's code
(``model/equations.py`` and its Φ): it is what a measured frequency response is
checked against, so it must be able to disagree. The linear part only: the
plant's mass, damping, stiffness, flexible mode, current loop and delay; the law's
velocity filter and its θ̂ᵀY − k_s s terms in q̈_r, q̇_r and q with the reference at
0. Friction, ripple and their estimates are left out (they have no linear part at
rest; see the README on what a friction compensator does to a measurement).
"""

from __future__ import annotations

import math
from typing import Any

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
    """Motor and load bodies joined by k_s and c_s (f_r their coupled resonance,
    k_s = μω_r², c_s = 2ζμω_r, μ = m_motor m_load / M), the force on the motor, the
    input held over each sample (a zero-order hold); y = the body the encoder is on."""
    control = _control()
    total = stage.mass_kg
    m_load = stage.flexible_mode_mass_ratio * total
    m_motor = total - m_load
    mu = m_motor * m_load / total
    w = 2.0 * math.pi * stage.flexible_mode_frequency_hz
    k_s, c_s = mu * w**2, 2.0 * stage.flexible_mode_damping_ratio * mu * w
    b, k = stage.damping_n_s_per_m, stage.stiffness_n_per_m
    a = [
        [0.0, 1.0, 0.0, 0.0],
        [-(k + k_s) / m_motor, -(b + c_s) / m_motor, k_s / m_motor, c_s / m_motor],
        [0.0, 0.0, 0.0, 1.0],
        [k_s / m_load, c_s / m_load, -k_s / m_load, -c_s / m_load],
    ]
    c = [[1.0, 0.0, 0.0, 0.0]] if stage.encoder_location == "motor" else [[0.0, 0.0, 1.0, 0.0]]
    continuous = control.ss(a, [[0.0], [1.0 / m_motor], [0.0], [0.0]], c, [[0.0]])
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
    body = flexible_plant(stage) if stage.flexible_mode_frequency_hz > 0 else rigid_plant(stage)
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

"""The exact margins (analysis/margins.py on analysis/linear_model.py's transfer
function) against a model of the loop written here on its own: the plant as a
continuous state space sampled with scipy's matrix exponential (not python-control,
not model/linear.py), the current loop and the delay as their difference equations'
responses, the law's feedback from its terms, all evaluated as numbers on a uniform
grid of 2 mHz; crossings by linear interpolation between its points; stability from
the closed loop's own time response."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from precision_stage_ros.analysis import linear_model
from precision_stage_ros.analysis.margins import RationalLoop, exact_margins
from precision_stage_ros.analysis.measured_margins import measured_margins
from precision_stage_ros.params.config import load_scenario

EXAMPLE = Path(__file__).resolve().parents[2] / "config" / "flexible_stage.yaml"
STEP_HZ = 0.002


def plant_matrices(stage):
    """Φ, Γ and the output row of the motor/load bodies (or the rigid body)."""
    dt = stage.dt_s
    m, b, k = stage.mass_kg, stage.damping_n_s_per_m, stage.stiffness_n_per_m
    if stage.flexible_mode_frequency_hz > 0:
        r = stage.flexible_mode_mass_ratio
        m2, m1 = r * m, (1 - r) * m  # load, motor
        w = 2 * math.pi * stage.flexible_mode_frequency_hz
        mu = m1 * m2 / m
        ks, cs = mu * w * w, 2 * stage.flexible_mode_damping_ratio * mu * w
        # x = [motor position, load position, motor velocity, load velocity]
        a = np.array(
            [
                [0, 0, 1, 0],
                [0, 0, 0, 1],
                [-(k + ks) / m1, ks / m1, -(b + cs) / m1, cs / m1],
                [ks / m2, -ks / m2, cs / m2, -cs / m2],
            ],
            dtype=float,
        )
        bvec = np.array([0, 0, 1 / m1, 0], dtype=float)
        out = np.array([1, 0, 0, 0] if stage.encoder_location == "motor" else [0, 1, 0, 0], float)
        big = np.zeros((5, 5))
        big[:4, :4], big[:4, 4] = a * dt, bvec * dt
        e = scipy.linalg.expm(big)
        return e[:4, :4], e[:4, 4], out
    # The rigid benchmark integrates semi-implicitly: v' = v + dt(u − bv − kx)/m, x' = x + dt v'.
    phi = np.array([[1 - dt * dt * k / m, dt * (1 - dt * b / m)], [-dt * k / m, 1 - dt * b / m]])
    return phi, np.array([dt * dt / m, dt / m]), np.array([1.0, 0.0])


def independent_loop(scenario, f_hz):
    stage, ctrl = scenario.stage, scenario.controller
    dt = stage.dt_s
    z = np.exp(2j * np.pi * f_hz * dt)
    phi, gamma, out = plant_matrices(stage)
    n = len(gamma)
    # P(z) = c (zI − Φ)⁻¹ Γ, one frequency at a time (a solve per point).
    body = np.array([out @ np.linalg.solve(zk * np.eye(n) - phi, gamma) for zk in z])
    actuator = z ** (-stage.actuator_delay_samples)
    if stage.current_loop_bandwidth_hz > 0:
        beta = math.exp(-2 * math.pi * stage.current_loop_bandwidth_hz * dt)
        actuator = actuator * (1 - beta) / (1 - beta / z)
    m, b, k = ctrl.initial_estimates[:3]
    lam, ks = ctrl.lambda_per_s, ctrl.ks_n_s_per_m
    alpha = math.exp(-2 * math.pi * ctrl.velocity_filter_cutoff_hz * dt)
    vhat = (1 - alpha) * (1 - 1 / z) / dt / (1 - alpha / z)  # v̂ per unit of y
    # u = m q̈_r + b q̇_r + k y − k_s s with e = y, ė = v̂: q̈_r = −λ v̂, q̇_r = −λ y,
    # s = v̂ + λ y; u = −C y.
    u_per_y = m * (-lam * vhat) + b * (-lam) + k - ks * (vhat + lam)
    return -u_per_y * body * actuator


def dense_figures(scenario):
    f = np.arange(STEP_HZ, 0.5 / scenario.stage.dt_s, STEP_HZ * 50)
    # A coarse pass finds where to look; then STEP_HZ around each feature.
    loop = independent_loop(scenario, f)
    mag = np.abs(loop)
    near = set()
    for i in np.nonzero(np.diff(np.sign(mag - 1)))[0]:
        near.add(float(f[i]))
    for i in np.nonzero(np.diff(np.sign(loop.imag)))[0]:
        near.add(float(f[i]))
    near.add(float(f[np.argmax(np.abs(1 / (1 + loop)))]))
    fine = np.unique(
        np.concatenate([np.arange(max(x - 1.0, STEP_HZ), x + 1.0, STEP_HZ) for x in near])
    )
    loop = independent_loop(scenario, fine)
    mag = np.abs(loop)
    gain = []
    for i in np.nonzero(np.diff(np.sign(mag - 1)))[0]:
        t = (mag[i] - 1) / (mag[i] - mag[i + 1])
        x = fine[i] + t * (fine[i + 1] - fine[i])
        phase = np.degrees(np.angle(loop[i] + t * (loop[i + 1] - loop[i])))
        gain.append((x, 180 + phase if phase <= 0 else phase - 180))
    phase_x = []
    for i in np.nonzero(np.diff(np.sign(loop.imag)))[0]:
        if loop[i].real < 0 and fine[i + 1] - fine[i] < 2 * STEP_HZ:
            t = loop[i].imag / (loop[i].imag - loop[i + 1].imag)
            value = loop[i] + t * (loop[i + 1] - loop[i])
            phase_x.append((fine[i] + t * (fine[i + 1] - fine[i]), -20 * math.log10(abs(value))))
    s = np.abs(1 / (1 + loop))
    return gain, phase_x, 20 * math.log10(s.max()), float(fine[np.argmax(s)])


CASES = {
    "shipped flexible stage": {},
    "600 Hz mode, ζ 0.01": {
        "flexible_mode_frequency_hz": 600.0,
        "flexible_mode_damping_ratio": 0.01,
    },
    "3 samples of delay": {"actuator_delay_samples": 3},
}


@pytest.mark.parametrize("case", [*CASES, "rigid benchmark"])
def test_the_exact_margins_are_those_of_an_independent_dense_model(case):
    scenario = (
        load_scenario()
        if case == "rigid benchmark"
        else load_scenario(EXAMPLE, overrides={"stage": CASES[case]})
    )
    exact = exact_margins(RationalLoop.of(linear_model.loop(scenario)))
    gain, phase, peak_db, peak_hz = dense_figures(scenario)
    assert exact.stable and exact.instability is None
    assert [c.frequency_hz for c in exact.gain_crossovers] == pytest.approx(
        [x for x, _ in gain], rel=1e-4, abs=2 * STEP_HZ
    )
    assert [c.margin for c in exact.gain_crossovers] == pytest.approx(
        [pm for _, pm in gain], abs=0.02
    )
    assert [c.frequency_hz for c in exact.phase_crossovers] == pytest.approx(
        [x for x, _ in phase], rel=1e-4, abs=2 * STEP_HZ
    )
    assert [c.margin for c in exact.phase_crossovers] == pytest.approx(
        [gm for _, gm in phase], abs=0.01
    )
    assert exact.sensitivity_peak_db == pytest.approx(peak_db, abs=0.005)
    assert exact.sensitivity_peak_hz == pytest.approx(peak_hz, abs=2 * STEP_HZ)
    assert exact.modulus_margin == pytest.approx(10 ** (-peak_db / 20), rel=1e-3)


def test_the_issue_figures_of_the_shipped_stage():
    # Issue 26: GM 19.4 dB at 448 Hz (verify said 30.4 at 204), |S|max 3.25 dB at
    # 273 Hz, and a second gain crossover near 258 Hz where the phase margin is least.
    exact = exact_margins(RationalLoop.of(linear_model.loop(load_scenario(EXAMPLE))))
    assert exact.gain_margin_db == pytest.approx(19.44, abs=0.01)
    assert exact.phase_crossover_hz == pytest.approx(447.8, abs=0.1)
    assert exact.sensitivity_peak_db == pytest.approx(3.25, abs=0.01)
    assert len(exact.gain_crossovers) == 3
    assert exact.gain_crossover_hz == pytest.approx(257.7, abs=0.1)
    assert exact.phase_margin_deg == pytest.approx(63.79, abs=0.02)


def test_three_samples_of_delay_lower_the_phase_margin_by_two_samples_at_the_crossover():
    # |L| does not depend on the delay, so the crossovers stay put and each phase
    # margin falls by exactly 2 dt ω_c (from one sample, as shipped, to three).
    one = exact_margins(RationalLoop.of(linear_model.loop(load_scenario(EXAMPLE))))
    three = exact_margins(
        RationalLoop.of(
            linear_model.loop(
                load_scenario(EXAMPLE, overrides={"stage": {"actuator_delay_samples": 3}})
            )
        )
    )
    dt = 1e-4
    for a, b in zip(one.gain_crossovers, three.gain_crossovers, strict=True):
        assert b.frequency_hz == pytest.approx(a.frequency_hz, rel=1e-9)
        drop = math.degrees(2 * dt * 2 * math.pi * a.frequency_hz)
        assert a.margin - b.margin == pytest.approx(drop, abs=1e-6)
    assert three.delay_margin_s == pytest.approx(one.delay_margin_s - 2 * dt, abs=1e-9)


def closed_loop_grows(scenario, samples=20_000) -> float:
    """The linear closed loop run as difference equations from a small kick: the ratio
    of its last |y| to its first (written here, not the package's simulation)."""
    stage, ctrl = scenario.stage, scenario.controller
    dt = stage.dt_s
    phi, gamma, out = plant_matrices(stage)
    x = np.zeros(len(gamma))
    x[0] = 1e-9  # the motor's position (the rigid body's); the load's stays at 0
    delay = [0.0] * stage.actuator_delay_samples
    beta = math.exp(-2 * math.pi * stage.current_loop_bandwidth_hz * dt)
    alpha = math.exp(-2 * math.pi * ctrl.velocity_filter_cutoff_hz * dt)
    m, b, k = ctrl.initial_estimates[:3]
    lam, ks = ctrl.lambda_per_s, ctrl.ks_n_s_per_m
    force = vhat = 0.0
    previous = float(out @ x)
    peak = 0.0
    for i in range(samples):
        y = float(out @ x)
        vhat = alpha * vhat + (1 - alpha) * (y - previous) / dt
        previous = y
        u = m * (-lam * vhat) + b * (-lam * y) + k * y - ks * (vhat + lam * y)
        delay.append(u)
        u = delay.pop(0)
        force = beta * force + (1 - beta) * u
        x = phi @ x + gamma * force
        if i > samples - 1000:
            peak = max(peak, abs(y))
    return peak / 1e-9


def test_a_non_collocated_encoder_is_an_unstable_loop_with_no_margins():
    load = load_scenario(EXAMPLE, overrides={"stage": {"encoder_location": "load"}})
    exact = exact_margins(RationalLoop.of(linear_model.loop(load)))
    assert exact.stable is False and exact.instability.startswith("unstable: a closed-loop pole")
    assert "|z| = 1.0054" in exact.instability
    assert math.isnan(exact.gain_margin_db) and math.isnan(exact.phase_margin_deg)
    # The loop written here grows by e^(ln 1.0054 · 20000) ≈ 5e46 over 2 s, and the
    # collocated one decays.
    assert closed_loop_grows(load) > 1e30
    assert closed_loop_grows(load_scenario(EXAMPLE)) < 1e-3


def test_lines_too_sparse_give_no_margin_but_the_lines_they_fell_between():
    # The old grid's 60 log-spaced lines at 3-2000 Hz on the model itself (a perfect
    # measurement): between 246 and 428 Hz there is none, and the mode is there.
    scenario = load_scenario(EXAMPLE)
    loop = RationalLoop.of(linear_model.loop(scenario))
    exact = exact_margins(loop)
    f = np.unique(np.round(np.geomspace(3, 2000, 60) * 3) / 3)
    f = f[np.abs(f - np.round(f)) > 1e-9]  # the old grid dropped the whole hertz
    measured = measured_margins(f, loop(f), np.ones(len(f), bool), model=loop, model_margins=exact)
    # The mode's two gain crossovers (245, 258 Hz) and the |S| peak (273 Hz) lie in
    # the gap: no number, but the lines it fell between.
    for name in ("phase_margin_deg", "sensitivity_peak_db"):
        assert math.isnan(getattr(measured, name))
        assert measured.unknown[name].startswith("not resolved: ")
        assert "427.667" in measured.unknown[name]  # the first line above the gap
    # No crossover is made up between the lines (python-control's spline put one at
    # 203.6 Hz, and 30.4 dB): the one phase crossover, at 448 Hz on a smooth stretch,
    # is read from its neighbours at 428 and 478 Hz, to within the tolerance.
    assert measured.gain_margin_db == pytest.approx(exact.gain_margin_db, abs=0.5)
    assert [round(c.frequency_hz) for c in measured.phase_crossovers] == [448]
    # On lines 0.25 Hz apart around every feature, the same model is resolved, and
    # matches its exact figures.
    dense = np.unique(
        np.concatenate([f, *(np.arange(c - 15, c + 15, 0.25) for c in (49.4, 250.0, 272.8, 447.8))])
    )
    resolved = measured_margins(
        dense, loop(dense), np.ones(len(dense), bool), model=loop, model_margins=exact
    )
    assert resolved.unknown == {}
    assert resolved.gain_margin_db == pytest.approx(exact.gain_margin_db, abs=0.05)
    assert resolved.phase_margin_deg == pytest.approx(exact.phase_margin_deg, abs=0.1)
    assert resolved.sensitivity_peak_db == pytest.approx(exact.sensitivity_peak_db, abs=0.05)

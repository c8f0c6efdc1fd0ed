"""The flexible stage's bodies: the motor body and one load body per flexible mode,
each load on a spring and a damper of its own to the motor (ROS-free, no numpy).

A mode's frequency is a coupled (free-free) resonance of all the bodies together, so
the springs are solved for: with the loads' own rates Λ_i = k_i/m_i (each load against
a motor held still), the bodies' non-zero resonances ω² are the roots of

    m_motor + Σ_i m_i Λ_i / (Λ_i − ω²) = 0,

one in each interval between consecutive Λ (and one above the last): Λ_1 < ω_1² < Λ_2
< ω_2² < … For one mode this is k_s = μ ω_r², μ = m_motor m_load / M, in closed form
(the lesson's two-body stage). For more, Newton's method on the Λ_i, each kept in its
interval, and the roots found again by bisection as the check. A damper is
c_i = 2 ζ_i k_i / ω_i (the one-mode formula c_s = 2ζμω_r).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ConfigError
from ..params.values import StageParams
from .codegen import TWO_PI
from .linear import Matrix, zero_order_hold


@dataclass(frozen=True)
class LoadBody:
    mass_kg: float
    spring_n_per_m: float
    damper_n_s_per_m: float


@dataclass(frozen=True)
class Bodies:
    motor_mass_kg: float
    loads: tuple[LoadBody, ...]
    """In the order of :meth:`StageParams.mass_modes`."""


def bodies(stage: StageParams) -> Bodies:
    """The motor and load bodies of ``stage`` (no loads for a rigid stage)."""
    modes = stage.mass_modes()
    total = stage.mass_kg
    masses = [mode.mass_ratio * total for mode in modes]
    motor = total - sum(masses)
    if len(modes) == 1:
        (mode,), (m_load,) = modes, masses
        mu = motor * m_load / total
        w_r = TWO_PI * mode.frequency_hz
        load = LoadBody(m_load, mu * w_r**2, 2.0 * mode.damping_ratio * mu * w_r)
        return Bodies(motor, (load,))
    omegas = [TWO_PI * mode.frequency_hz for mode in modes]
    rates = load_rates(motor, masses, [w**2 for w in omegas])
    loads = tuple(
        LoadBody(m, m * rate, 2.0 * mode.damping_ratio * m * rate / w)
        for m, rate, mode, w in zip(masses, rates, modes, omegas)
    )
    return Bodies(motor, loads)


def _secular(motor: float, masses: list[float], rates: list[float], w2: float) -> float:
    return motor + sum(m * r / (r - w2) for m, r in zip(masses, rates))


def resonances(motor: float, masses: list[float], rates: list[float]) -> list[float]:
    """The bodies' non-zero resonances ω² (ascending) for the loads' rates Λ_i, by
    bisection on the secular equation in each interval (the check of :func:`load_rates`)."""
    poles = sorted(rates)
    out = []
    for j, low in enumerate(poles):
        high = poles[j + 1] if j + 1 < len(poles) else 2.0 * low
        while j + 1 == len(poles) and _secular(motor, masses, rates, high) < 0.0:
            high *= 2.0
        a, b = low, high
        for _ in range(200):  # the interval halves each time: 200 is past any float's
            mid = 0.5 * (a + b)
            if mid in (a, b):
                break
            # The secular function rises from −∞ just above a pole to +∞ below the next.
            if _secular(motor, masses, rates, mid) < 0.0:
                a = mid
            else:
                b = mid
        out.append(0.5 * (a + b))
    return out


def load_rates(motor: float, masses: list[float], targets: list[float]) -> list[float]:
    """Λ_i = k_i/m_i that make the bodies' resonances ``targets`` (ω², in the masses'
    order), by Newton's method; ConfigError when none do."""
    order = sorted(range(len(targets)), key=lambda i: targets[i])
    # Load i sits in the interval below its own resonance, above the next lower one.
    lows = {i: (targets[order[n - 1]] if n else 0.0) for n, i in enumerate(order)}
    total = motor + sum(masses)

    def residual(r: list[float]) -> list[float]:
        return [_secular(motor, masses, r, w2) / total for w2 in targets]

    def inside(r: list[float]) -> bool:
        return all(lows[i] < r[i] < targets[i] for i in range(len(r)))

    def newton(rates: list[float]) -> list[float]:
        error = residual(rates)
        for _ in range(200):
            size = max(abs(e) for e in error)
            if size < 1e-14:
                break
            jacobian = [
                [-m * w2 / (r - w2) ** 2 / total for m, r in zip(masses, rates)] for w2 in targets
            ]
            step = _solve(jacobian, [-e for e in error])
            t = 1.0
            while t > 1e-12:
                trial = [r + t * s for r, s in zip(rates, step)]
                if inside(trial) and max(abs(e) for e in residual(trial)) < size:
                    rates, error = trial, residual(trial)
                    break
                t *= 0.5
            else:
                break  # no step inside the intervals lowers the error: a local minimum
        return rates

    wanted = sorted(targets)
    # Start from each load against the motor alone; where Newton stalls, from points
    # across the intervals (measured on 3,000 random feasible sets of 2 to 4 modes:
    # the first start alone leaves 10 unsolved, all six 2, both of 4 close modes).
    alone = [w2 * motor / (motor + m) for m, w2 in zip(masses, targets)]
    starts = [[a if lows[i] < a < targets[i] else -1.0 for i, a in enumerate(alone)]]
    starts += [[lows[i] + f * (w2 - lows[i]) for i, w2 in enumerate(targets)] for f in _SPREAD]
    for start in starts:
        rates = [
            r if r > 0.0 else lows[i] + 0.5 * (targets[i] - lows[i]) for i, r in enumerate(start)
        ]
        rates = newton(rates)
        found = resonances(motor, masses, rates)
        if all(abs(f - w) <= 1e-9 * w for f, w in zip(found, wanted)):
            return rates
    raise ConfigError(
        "flexible_modes: found no springs that give the resonances "
        f"{[round(math.sqrt(w) / TWO_PI, 6) for w in wanted]!r} Hz with the mass ratios "
        f"{[m / total for m in masses]!r}: Newton's method found none from {len(starts)} "
        "starts (resonances this close together with loads this heavy may have none)"
    )


_SPREAD = (0.5, 0.9, 0.1, 0.99, 0.01)


def _solve(a: list[list[float]], b: list[float]) -> list[float]:
    """x of A x = b, by Gaussian elimination with partial pivoting (A is small)."""
    n = len(b)
    m = [row[:] + [b[i]] for i, row in enumerate(a)]
    for col in range(n):
        pivot = max(range(col, n), key=lambda r: abs(m[r][col]))
        m[col], m[pivot] = m[pivot], m[col]
        for r in range(col + 1, n):
            f = m[r][col] / m[col][col]
            m[r] = [x - f * y for x, y in zip(m[r], m[col])]
    x = [0.0] * n
    for r in range(n - 1, -1, -1):
        x[r] = (m[r][n] - sum(m[r][c] * x[c] for c in range(r + 1, n))) / m[r][r]
    return x


def flexible_matrices(stage: StageParams) -> tuple[Matrix, list[float]]:
    """(Φ, Γ) over one sample of the state [x v x_load_0 v_load_0 x_load_1 …] with the
    force w on the motor body held over it (:func:`.linear.zero_order_hold`)."""
    body = bodies(stage)
    motor, loads = body.motor_mass_kg, body.loads
    b, k = stage.damping_n_s_per_m, stage.stiffness_n_per_m
    n = 2 + 2 * len(loads)
    a = [[0.0] * n for _ in range(n)]
    spring, damper = k, b
    for load in loads:
        spring, damper = spring + load.spring_n_per_m, damper + load.damper_n_s_per_m
    a[0][1] = 1.0
    a[1][0], a[1][1] = -spring / motor, -damper / motor
    for i, load in enumerate(loads):
        x_i, v_i = 2 + 2 * i, 3 + 2 * i
        k_s, c_s, m = load.spring_n_per_m, load.damper_n_s_per_m, load.mass_kg
        a[1][x_i], a[1][v_i] = k_s / motor, c_s / motor
        a[x_i][v_i] = 1.0
        a[v_i][0], a[v_i][1], a[v_i][x_i], a[v_i][v_i] = k_s / m, c_s / m, -k_s / m, -c_s / m
    force = [0.0] * n
    force[1] = 1.0 / motor
    return zero_order_hold(a, force, stage.dt_s)

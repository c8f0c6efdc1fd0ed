"""Unrolled per-sample kernels for the controller's vector arithmetic.

θ̂ has a handful of elements (4 + 2·N_h), and a Python loop over them costs
more than the arithmetic. These factories write the loop out once per
configuration, as straight-line code with the constants bound in. The
arithmetic is exactly that of the reference program, element by element and
in the same order, so the results are bit-for-bit those of the loop form
(``test_kernels.py`` checks this).
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

DotEnergy = Callable[[Sequence[float], Sequence[float]], "tuple[float, float]"]
Update = Callable[[Sequence[float], Sequence[float], float, float], "list[float]"]


def _compile(source: str, name: str, constants: dict[str, object]) -> Callable[..., object]:
    namespace: dict[str, object] = dict(constants)
    exec(compile(source, f"<precision_stage_ros.kernels.{name}>", "exec"), namespace)  # noqa: S102
    return namespace[name]  # type: ignore[return-value]


def make_dot_energy(n: int) -> DotEnergy:
    """(θᵀY, YᵀY), each summed left to right from 0.0."""
    t = ", ".join(f"t{i}" for i in range(n))
    y = ", ".join(f"y{i}" for i in range(n))
    dot = " + ".join(f"t{i} * y{i}" for i in range(n)) or "0.0"
    energy = " + ".join(f"y{i} * y{i}" for i in range(n)) or "0.0"
    source = (f"def dot_energy(theta, y):\n"
              f"    {t}, = theta\n    {y}, = y\n"
              f"    return {dot}, {energy}\n")
    return _compile(source, "dot_energy", {})  # type: ignore[return-value]


def make_update(*, neg_gains: Sequence[float], nominal: Sequence[float],
                lower: Sequence[float], upper: Sequence[float], dt_s: float,
                sigma_per_s: float) -> Update:
    """θ̂ ← clip(θ̂ + dt·(−Γ Y s / norm − σ(θ̂ − θ₀)), lower, upper)."""
    n = len(neg_gains)
    constants: dict[str, object] = {"dt": dt_s, "sigma": sigma_per_s}
    lines = ["def update(theta, y, s, norm):"]
    lines.append(f"    {', '.join(f't{i}' for i in range(n))}, = theta")
    lines.append(f"    {', '.join(f'y{i}' for i in range(n))}, = y")
    for i in range(n):
        constants.update({f"g{i}": neg_gains[i], f"c{i}": nominal[i],
                          f"lo{i}": lower[i], f"hi{i}": upper[i]})
        lines.append(f"    n{i} = t{i} + dt * (g{i} * y{i} * s / norm - sigma * (t{i} - c{i}))")
        # np.clip(x, lo, hi) == min(max(x, lo), hi)
        lines.append(f"    n{i} = hi{i} if n{i} > hi{i} else (lo{i} if n{i} < lo{i} else n{i})")
    lines.append(f"    return [{', '.join(f'n{i}' for i in range(n))}]")
    return _compile("\n".join(lines) + "\n", "update", constants)  # type: ignore[return-value]


Multisine = Callable[[float], "tuple[float, float, float]"]


def make_multisine(amplitudes_m: Sequence[float], frequencies_hz: Sequence[float]) -> Multisine:
    """t ↦ (Σ a sin(wt), Σ (a·w) cos(wt), Σ (−a·w²) sin(wt)), w = 2πf."""
    constants: dict[str, float] = {}
    lines = ["def multisine(t):"]
    q, v, a = [], [], []
    for i, (amp, f) in enumerate(zip(amplitudes_m, frequencies_hz)):
        w = 2.0 * math.pi * f
        # The products keep the reference program's order: a·w·cos and −a·w²·sin.
        constants.update({f"w{i}": w, f"a{i}": amp, f"aw{i}": amp * w, f"naw2{i}": -amp * w**2})
        lines.append(f"    s{i} = sin(w{i} * t)")
        lines.append(f"    c{i} = cos(w{i} * t)")
        q.append(f"a{i} * s{i}")
        v.append(f"aw{i} * c{i}")
        a.append(f"naw2{i} * s{i}")
    lines.append(f"    return {' + '.join(q) or '0.0'}, {' + '.join(v) or '0.0'}, "
                 f"{' + '.join(a) or '0.0'}")
    return _compile("\n".join(lines) + "\n", "multisine",  # type: ignore[return-value]
                    {"sin": math.sin, "cos": math.cos, **constants})

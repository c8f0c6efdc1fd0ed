"""Exact discretisation of a linear system held over a sample (ROS-free, no numpy).

For ẋ = A x + B w with w constant over [t_k, t_k + dt) (a zero-order hold),
x_(k+1) = Φ x_k + Γ w_k with Φ = e^(A dt) and Γ = ∫₀^dt e^(A s) ds B, both read off
the exponential of the augmented matrix [[A, B], [0, 0]]·dt (Van Loan). The
matrices are small (the flexible stage has four states), so plain Python does:
scaling and squaring with a Taylor series, accurate to rounding for the norms
a sampled mechanical system has (‖A dt‖ of order 1).
"""

from __future__ import annotations

from collections.abc import Sequence

Matrix = list[list[float]]


def _multiply(a: Matrix, b: Matrix) -> Matrix:
    n = len(a)
    return [[sum(a[i][k] * b[k][j] for k in range(n)) for j in range(n)] for i in range(n)]


def expm(m: Sequence[Sequence[float]]) -> Matrix:
    """e^M of a square matrix."""
    n = len(m)
    norm = max(sum(abs(x) for x in row) for row in m)  # the ∞-norm
    squarings = 0
    while norm > 0.5:
        norm /= 2.0
        squarings += 1
    scale = 2.0**-squarings
    a = [[x * scale for x in row] for row in m]
    result = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    term = [row[:] for row in result]
    # ‖A‖ ≤ 0.5: the terms fall below 1e-17 of the sum by the 20th.
    for order in range(1, 21):
        term = [[x / order for x in row] for row in _multiply(term, a)]
        result = [[r + t for r, t in zip(rr, tr)] for rr, tr in zip(result, term)]
    for _ in range(squarings):
        result = _multiply(result, result)
    return result


def zero_order_hold(
    a: Sequence[Sequence[float]], b: Sequence[float], dt_s: float
) -> tuple[Matrix, list[float]]:
    """(Φ, Γ) of ẋ = A x + B w sampled every ``dt_s`` with w held over each sample."""
    n = len(a)
    augmented = [[a[i][j] * dt_s for j in range(n)] + [b[i] * dt_s] for i in range(n)]
    augmented.append([0.0] * (n + 1))
    e = expm(augmented)
    return [row[:n] for row in e[:n]], [row[n] for row in e[:n]]

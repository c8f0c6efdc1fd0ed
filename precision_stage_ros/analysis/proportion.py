"""A share of runs and its 95 % confidence interval (Wilson's score interval).

A sweep's share failing a criterion is a binomial proportion k/n. Wilson's interval
keeps inside [0, 1] and covers near its nominal 95 % down to a few runs and at
shares near 0 or 1, where the normal (Wald) interval collapses to a point (0 of 50
failing is not "certainly never"): with z = Φ⁻¹(0.975),

    centre = (p + z²/2n) / (1 + z²/n),
    half   = z / (1 + z²/n) · √(p(1 − p)/n + z²/4n²).

No runs: no share and no interval (the caller says "unknown").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Z_95 = 1.959963984540054
"""Φ⁻¹(0.975), the standard normal's 97.5 % quantile."""


@dataclass(frozen=True)
class Share:
    count: int
    runs: int

    @property
    def value(self) -> float:
        return self.count / self.runs if self.runs else math.nan

    def interval(self, z: float = Z_95) -> tuple[float, float]:
        """Wilson's score interval (NaN, NaN without runs)."""
        n = self.runs
        if n == 0:
            return math.nan, math.nan
        p = self.count / n
        denominator = 1.0 + z * z / n
        centre = (p + z * z / (2.0 * n)) / denominator
        half = z / denominator * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n))
        # At k = 0 (or n) the bound is 0 (or 1) exactly; rounding must not leave it outside.
        low = 0.0 if self.count == 0 else max(0.0, centre - half)
        high = 1.0 if self.count == n else min(1.0, centre + half)
        return low, high

    def as_dict(self) -> dict[str, object]:
        low, high = self.interval()
        known = self.runs > 0
        return {
            "count": self.count,
            "runs": self.runs,
            "share": self.value if known else None,
            "ci95": [low, high] if known else None,
        }

    def describe(self) -> str:
        if not self.runs:
            return "unknown (no runs)"
        low, high = self.interval()
        return (
            f"{self.count}/{self.runs} ({100 * self.value:.1f} %, 95 % CI "
            f"{100 * low:.1f}-{100 * high:.1f} %)"
        )

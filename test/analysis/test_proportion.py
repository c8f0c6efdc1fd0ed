"""A share and its 95 % interval: Wilson's, as scipy computes it (an implementation
written apart), with the closed forms at the ends, and unknown without runs."""

from __future__ import annotations

import math

import pytest

from precision_stage_ros.analysis.proportion import Z_95, Share


@pytest.mark.parametrize("runs", [1, 2, 5, 9, 40, 1000, 100_000])
def test_the_interval_is_wilsons_as_scipy_computes_it(runs):
    from scipy.stats import binomtest

    for count in sorted({0, 1, runs // 3, runs // 2, runs - 1, runs}):
        if not 0 <= count <= runs:
            continue
        expected = binomtest(count, runs).proportion_ci(confidence_level=0.95, method="wilson")
        low, high = Share(count, runs).interval()
        assert low == pytest.approx(expected.low, abs=1e-12)
        assert high == pytest.approx(expected.high, abs=1e-12)
        assert low <= count / runs <= high


def test_none_failing_is_not_certainly_never():
    """0 of n: the interval is [0, z²/(n + z²)], not the single point 0."""
    for runs in (9, 100, 100_000):
        low, high = Share(0, runs).interval()
        assert low == 0.0
        assert high == pytest.approx(Z_95**2 / (runs + Z_95**2), rel=1e-12)
        assert Share(runs, runs).interval() == (pytest.approx(1 - high, rel=1e-12), 1.0)


def test_no_runs_is_unknown():
    share = Share(0, 0)
    assert math.isnan(share.value) and all(math.isnan(x) for x in share.interval())
    assert share.as_dict()["ci95"] is None and share.describe().startswith("unknown")

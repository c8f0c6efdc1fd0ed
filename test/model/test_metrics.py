"""The benchmark's metrics: written once, the same bits from numpy arrays and from
the plain columns a simulated run writes."""

from __future__ import annotations

from array import array

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from precision_stage_ros.model.metrics import pairwise_sum, tracking_metrics

# Lengths around numpy's unrolling (8), its block (128) and its buffer (8192).
lengths = st.one_of(
    st.integers(0, 300), st.sampled_from([1023, 1024, 1025, 8191, 8192, 8193, 20000])
)


@settings(max_examples=300, deadline=None)
@given(lengths, st.integers(0, 2**32 - 1))
def test_pairwise_sum_is_numpys_sum_to_the_last_bit(n, seed):
    values = np.random.default_rng(seed).normal(scale=1e-5, size=n) ** 2
    assert pairwise_sum(array("d", values)) == float(np.add.reduce(values))
    # and the reference program's mean, times n, is built on that very sum
    if n:
        assert pairwise_sum(array("d", values)) / n == float(np.mean(values))


@settings(max_examples=200, deadline=None)
@given(lengths, st.integers(0, 2**32 - 1), st.floats(0.0, 2.5))
def test_plain_columns_and_numpy_arrays_give_the_same_metrics(n, seed, settling_time_s):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-4 * rng.uniform(1, 30)
    e = rng.normal(scale=2e-5, size=n)
    e[rng.random(n) < 0.02] = np.nan  # rejected samples carry no error
    u = rng.normal(scale=2.0, size=n)
    sat = rng.random(n) < 0.1
    plain = tracking_metrics(
        time_s=array("d", t),
        error_m=array("d", e),
        force_n=array("d", u),
        saturated=bytearray(sat.astype(np.uint8).tobytes()),
        settling_time_s=settling_time_s,
    )
    arrays = tracking_metrics(
        time_s=t, error_m=e, force_n=u, saturated=sat, settling_time_s=settling_time_s
    )
    assert repr(plain) == repr(arrays)  # NaN where nothing settled, in both
    settled = e[(t >= settling_time_s) & np.isfinite(e)]
    if settled.size:  # the reference program's own expression
        assert arrays.rms_error_um == float(1.0e6 * np.sqrt(np.mean(settled**2)))
        assert arrays.peak_error_um == float(1.0e6 * np.max(np.abs(settled)))
    assert arrays.saturated_samples == int(sat.sum())


def test_a_nan_force_is_the_max_force_in_both_forms():
    for make in (list, np.array):
        m = tracking_metrics(
            time_s=make([0.0, 1.0, 2.0]),
            error_m=make([0.0, 1e-6, 1e-6]),
            force_n=make([1.0, float("nan"), 3.0]),
            saturated=make([False, False, False]),
            settling_time_s=0.0,
        )
        assert np.isnan(m.max_force_n)

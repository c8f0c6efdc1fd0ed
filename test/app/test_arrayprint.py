"""``arrayprint.array_str`` writes what numpy's ``str(array)`` writes."""

from __future__ import annotations

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from precision_stage_ros.app.arrayprint import array_str

finite = st.floats(allow_nan=False, allow_infinity=False)
# Values of one scale, as a parameter vector often is, and of any scale at all.
scaled = st.tuples(st.integers(-12, 12), st.lists(st.floats(-10, 10), min_size=1, max_size=30))


@settings(max_examples=3000, deadline=None)
@given(st.lists(finite, min_size=1, max_size=40))
@example([0.45, 10.0, 180.0, 0.2, 0.0, 0.0])  # the benchmark's initial estimates
@example([0.4397199871204891, 10.020275639555294, 180.00012000068799, 0.5866790038652328])
@example([-0.0, 0.0, 1e-4, 9.9999999999e7, 1e8])  # at the scientific-notation edges
@example([0.999999999, 9.9999999996, 123456.123456789])  # rounding carries a digit
def test_any_finite_vector_prints_as_numpy_prints_it(values):
    assert array_str(values) == str(np.array(values, dtype=float))


@settings(max_examples=2000, deadline=None)
@given(scaled)
def test_vectors_of_one_scale_print_as_numpy_prints_them(case):
    exponent, mantissas = case
    values = [m * 10.0**exponent for m in mantissas]
    assert array_str(values) == str(np.array(values, dtype=float))


def test_what_it_does_not_write_itself_numpy_does():
    for values in ([], [float("nan"), 1.0], [float("inf")], [1.0] * 1001, [2.225073858507e-311]):
        assert array_str(values) == str(np.array(values, dtype=float))

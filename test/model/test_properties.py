"""Property tests: no input drives θ̂ out of its bounds or the force non-finite."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from precision_stage_ros.model.controller import AdaptiveController
from precision_stage_ros.params.values import controller_params_from_values

positions = st.lists(
    st.floats(min_value=-1.0, max_value=1.0, allow_nan=False), min_size=1, max_size=200
)
gains = st.lists(st.floats(min_value=0.0, max_value=1e9), min_size=6, max_size=6)


@settings(max_examples=150, deadline=None)
@given(
    samples=positions,
    adaptation_gains=gains,
    force_limit=st.floats(min_value=1e-3, max_value=1e3),
    mode=st.sampled_from(["fixed", "adaptive"]),
)
def test_estimates_stay_in_bounds_and_force_is_finite(samples, adaptation_gains, force_limit, mode):
    params = controller_params_from_values(
        {"adaptation_gains": adaptation_gains, "force_limit_n": force_limit, "mode": mode}
    )
    ctrl = AdaptiveController(params)
    for k, q in enumerate(samples):
        out = ctrl.step(k, q)
        assert math.isfinite(out.force_n)
        assert abs(out.force_n) <= force_limit
        for th, lo, hi in zip(ctrl.estimates, params.lower_bounds, params.upper_bounds):
            assert lo <= th <= hi

"""Two scenarios per pass of the sample loop (evaluate/lanes.py): each lane is its own
one-lane run, a lane that bails stops alone, and an odd last scenario is its own run."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from precision_stage_ros.evaluate.batch import simulate_batch
from precision_stage_ros.evaluate.lanes import paired_loop
from precision_stage_ros.evaluate.simulation import simulate
from precision_stage_ros.params.config import load_scenario

# A toy loop over rows of P: a state that grows, a bail when it passes P[n, 1], a
# second bail on another condition later in the sample, and an output per sample.
PER_SCENARIO = ["gain = P[n, 0]", "limit = P[n, 1]", "x = 1.0", "status[n] = 0"]
SAMPLE = [
    "y = x * gain",
    "if y > limit:",
    "    status[n] = k + 1",
    "    break",
    "x = y + 0.5",
    "if x != x:",
    "    status[n] = -(k + 1)",
    "    break",
    "out[n, k] = x",
]
FINAL = ["last[n] = x"]
SAMPLES = 12


def one_lane(P, out, last, status):
    """The loop as the one-lane kernel writes it, by hand (the reference)."""
    for n in range(P.shape[0]):
        gain, limit, x = P[n, 0], P[n, 1], 1.0
        status[n] = 0
        for k in range(SAMPLES):
            y = x * gain
            if y > limit:
                status[n] = k + 1
                break
            x = y + 0.5
            if x != x:
                status[n] = -(k + 1)
                break
            out[n, k] = x
        last[n] = x


def paired(P, out, last, status):
    lines = ["def run(P, out, last, status):", *paired_loop(PER_SCENARIO, SAMPLE, FINAL)]
    namespace: dict = {"samples": SAMPLES}
    exec("\n".join(lines), namespace)
    namespace["run"](P, out, last, status)


@pytest.mark.parametrize(
    "rows",
    [
        [(1.5, 1e9), (1.1, 1e9)],  # neither bails
        [(1.5, 20.0), (1.1, 1e9)],  # a bails, b runs on
        [(1.1, 1e9), (3.0, 5.0)],  # b bails, a runs on
        [(2.0, 3.0), (3.0, 5.0)],  # both bail, at different samples
        [(1.5, 20.0), (1.1, 1e9), (1.3, 8.0), (2.0, 1e9)],  # two pairs
        [(1.5, 20.0), (1.1, 1e9), (1.3, 8.0)],  # an odd last row, in both lanes
        [(1.3, 8.0)],  # one row alone
    ],
)
def test_each_lane_is_its_own_one_lane_run(rows):
    P = np.array(rows, dtype=float)
    want = [np.zeros((len(rows), SAMPLES)), np.zeros(len(rows)), np.zeros(len(rows), dtype=int)]
    got = [np.zeros((len(rows), SAMPLES)), np.zeros(len(rows)), np.zeros(len(rows), dtype=int)]
    one_lane(P, *want)
    paired(P, *got)
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)
    # The cases cover what they say: bails where the rows' limits are low.
    assert [bool(s) for s in want[2]] == [limit < 1e9 for _, limit in rows]


def test_the_only_break_is_the_loops_own_end():
    text = "\n".join(paired_loop(PER_SCENARIO, SAMPLE, FINAL))
    assert text.count("break") == 1  # once both lanes are done


def test_a_bail_with_an_else_is_refused():
    sample = ["if x > 1.0:", "    break", "else:", "    x = 0.0"]
    with pytest.raises(ValueError, match="else"):
        paired_loop(["x = P[n, 0]"], sample, [])


def test_a_batch_with_a_bailing_lane_and_an_odd_row_is_each_rows_simulate():
    """Real kernels: the benchmark's scenario with a few masses, one of them with a jump
    limit its run crosses (the supervisor's case), so that it bails beside a lane that
    does not, and an odd count so the last row runs alone."""
    base = load_scenario(overrides={"stage": {"duration_s": 0.3}})
    scenarios = []
    for i, mass_kg in enumerate([0.5, 0.6, 0.7, 0.8, 0.9]):
        ctrl = base.controller
        if i in (1, 2):  # the second lane of the first pair, the first of the second
            ctrl = replace(ctrl, max_position_jump_m=1e-7)
        scenarios.append((replace(base.stage, mass_kg=mass_kg), ctrl))
    results = simulate_batch(scenarios)
    assert [r.supervised for r in results] == [False, True, True, False, False]
    for (stage, ctrl), result in zip(scenarios, results):
        trace = simulate(stage, ctrl)
        np.testing.assert_array_equal(result.error_m, trace.error_m)
        np.testing.assert_array_equal(result.force_n, trace.force_n)
        assert result.final_estimates == trace.final_estimates

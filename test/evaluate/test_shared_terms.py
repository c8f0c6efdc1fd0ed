"""The terms a batch shares are computed once, and every row stays its own simulate."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from precision_stage_ros.evaluate import batch
from precision_stage_ros.evaluate.batch import kernel_structures, simulate_batch, structure_of
from precision_stage_ros.evaluate.shared_terms import shared_terms
from precision_stage_ros.evaluate.simulation import simulate, true_errors
from precision_stage_ros.params.config import load_scenario
from precision_stage_ros.params.modes import ControlMode

START = ("x = x0", "v = 0.0")
SAMPLE = (
    "t = k * dt",
    "s = sin(w * t)",  # shared: w and dt agree, t is from them alone
    "q = a * s",  # shared but no call: computed where it is, from the loaded s
    "f = tanh(v / vs)",  # reads the state
    "g = m * x + c * cos(w * t)",  # a shared part inside a statement that is not
    "h = sin(x)",
    "h = h + sin(w)",  # h is assigned twice: never shared, though sin(w) is
    "if x > 0.0:",
    "    x = x - sin(2.0 * t)",
    "v = v + dt * (f + g + q)",
)


def test_what_is_shared_is_what_reads_shared_symbols_alone():
    got = shared_terms(START, SAMPLE, frozenset({"w", "dt", "a", "vs", "c"}))
    assert got.sample == (
        "t = k * dt",
        "s = TAB[k, 0]",
        "q = a * s",
        "f = tanh(v / vs)",
        "g = m * x + TAB[k, 1]",
        "h = sin(x)",
        "h = h + TAB[k, 2]",
        "if x > 0.0:",
        "    x = x - TAB[k, 3]",
        "v = v + dt * (f + g + q)",
    )
    # Row k of the table: the same expressions over the same inputs, in order.
    assert got.table == (
        "t = k * dt",
        "s = sin(w * t)",
        "TAB[k, 0] = s",
        "q = a * s",
        "TAB[k, 1] = c * cos(w * t)",
        "TAB[k, 2] = sin(w)",
        "TAB[k, 3] = sin(2.0 * t)",
    )
    assert got.terms == 4


def test_a_symbol_the_batch_does_not_share_shares_nothing():
    got = shared_terms(START, SAMPLE, frozenset({"a", "vs", "c"}))  # dt and w vary
    assert got.terms == 0 and got.sample == SAMPLE


def _mass_sweep(count: int, duration_s: float = 0.2):
    """A sweep's batch: the mass and the friction vary; the reference, the noise and the
    disturbance do not; both modes."""
    base = load_scenario()
    out = []
    for i in range(count):
        stage = replace(
            base.stage,
            duration_s=duration_s,
            mass_kg=0.4 + 0.05 * i,
            coulomb_friction_n=0.2 + 0.1 * (i % 5),
        )
        mode = ControlMode.ADAPTIVE if i % 2 else ControlMode.FIXED
        out.append((stage, base.with_mode(mode).controller))
    return out


def _assert_own_simulate(scenarios, results):
    for (stage, ctrl), result in zip(scenarios, results):
        trace = simulate(stage, ctrl)
        assert not result.supervised
        assert np.array_equal(result.error_m, trace.error_m)
        assert np.array_equal(result.force_n, trace.force_n)
        assert np.array_equal(result.measured_m, trace.measured_position_m)
        np.testing.assert_array_equal(result.true_error_m, true_errors(trace, ctrl))
        assert result.final_estimates == trace.final_estimates


def test_a_batch_computes_the_reference_noise_and_disturbance_once_to_the_bit():
    scenarios = _mass_sweep(8)
    (structure,) = kernel_structures(scenarios, None)
    # The benchmark's reference (2 sines, 2 cosines), its noise and its disturbance.
    assert structure.terms == 6
    assert "TAB[k," in structure.source
    _assert_own_simulate(scenarios, simulate_batch(scenarios))
    # And the same bits as the kernel without a table.
    plain = simulate_batch(scenarios, shared=())
    for with_table, without in zip(simulate_batch(scenarios), plain):
        assert np.array_equal(with_table.error_m, without.error_m)
        assert with_table.final_estimates == without.final_estimates


def test_a_hint_the_rows_contradict_is_not_trusted():
    scenarios = [
        (replace(stage, disturbance_amplitude_n=0.1 * i), ctrl)
        for i, (stage, ctrl) in enumerate(_mass_sweep(4))
    ]
    every_column = set(structure_of(*scenarios[0])[0].columns)
    (structure,) = kernel_structures(scenarios, every_column)
    # The disturbance's amplitude varies: its product is not shared, its sine is.
    # (each lane's, evaluate/lanes.py)
    assert structure.terms == 6 and "disturbance_amplitude__a * TAB[k, 5]" in structure.source
    _assert_own_simulate(scenarios, simulate_batch(scenarios, shared=every_column))


def test_a_table_too_large_to_make_whole_is_filled_in_blocks_to_the_bit(monkeypatch):
    """500 samples in blocks of 64 (seven whole and a part), five rows (the odd last
    one fills both lanes), the second row bailing (the supervisor's case) while its
    pair's other lane runs on through the blocks after it."""
    monkeypatch.setattr(batch, "TABLE_BYTES", 1000)  # 500 samples x 6 terms need 24 kB
    monkeypatch.setattr(batch, "TABLE_BLOCK", 64)
    scenarios = _mass_sweep(5, duration_s=0.05)
    stage, ctrl = scenarios[1]
    scenarios[1] = (stage, replace(ctrl, max_position_jump_m=1e-7))
    (structure,) = kernel_structures(scenarios, None)
    assert (structure.terms, structure.block, structure.table_rows) == (6, 64, 64)
    assert "TAB[k & 63, 0]" in structure.source and "TAB[k," not in structure.source
    results = simulate_batch(scenarios)
    assert [r.supervised for r in results] == [False, True, False, False, False]
    for (stage, ctrl), result in zip(scenarios, results):
        trace = simulate(stage, ctrl)  # (the supervised row's rejected samples are NaN)
        np.testing.assert_array_equal(result.error_m, trace.error_m)
        np.testing.assert_array_equal(result.force_n, trace.force_n)
        np.testing.assert_array_equal(result.measured_m, trace.measured_position_m)
        assert result.final_estimates == trace.final_estimates


def test_a_block_that_is_not_a_power_of_two_is_refused(monkeypatch):
    monkeypatch.setattr(batch, "TABLE_BYTES", 1000)
    monkeypatch.setattr(batch, "TABLE_BLOCK", 100)
    with pytest.raises(ValueError, match="100 samples"):
        kernel_structures(_mass_sweep(2, duration_s=0.05), None)

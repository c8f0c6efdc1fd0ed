"""The multisine excitation: its lines are on the period's grid and carry all of its
power, its peak is the one asked for, and the loop adds it at the plant input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from precision_stage_ros.errors import ConfigError
from precision_stage_ros.evaluate.simulation import simulate
from precision_stage_ros.model.excitation import (
    excitation_bins,
    excitation_lines_hz,
    excitation_table,
)
from precision_stage_ros.params.config import load_scenario

MULTISINE = {
    "excitation": "multisine",
    "excitation_amplitude_n": 0.3,
    "excitation_min_hz": 20.0,
    "excitation_max_hz": 2000.0,
    "excitation_lines": 25,
    "excitation_period_samples": 2000,
    # The multisine alone: a reference's harmonics would take every line of a 5 Hz
    # grid (its 1 Hz fundamental divides them all; see the last test).
    "reference_amplitudes_m": [0.0, 0.0],
}


def controller(**overrides):
    return load_scenario(overrides={"controller": {**MULTISINE, **overrides}}).controller


@pytest.mark.parametrize("optimised", [True, False])
def test_every_line_is_on_the_grid_and_holds_all_the_power(optimised):
    params = controller(excitation_crest_optimised=optimised)
    bins = excitation_bins(params)
    assert list(bins) == sorted(set(bins)) and bins[0] >= 1 and bins[-1] < 1000
    lines = excitation_lines_hz(params)
    assert lines[0] >= 20.0 and lines[-1] <= 2000.0
    # Log-spaced: the ratio between neighbours is about (2000/20)^(1/24) ≈ 1.21.
    ratios = np.diff(np.log(lines))
    assert np.median(ratios) == pytest.approx(math.log(100.0) / 24, rel=0.2)
    table = np.array(excitation_table(params))
    assert len(table) == 2000
    assert np.max(np.abs(table)) == pytest.approx(0.3, rel=1e-12)  # the peak asked for
    spectrum = np.abs(np.fft.rfft(table))
    excited = np.zeros(len(spectrum), dtype=bool)
    excited[list(bins)] = True
    # A whole period: the power is at the excited bins and nowhere else ...
    assert np.max(spectrum[~excited]) < 1e-9 * np.max(spectrum[excited])
    # ... and every line has the same amplitude (a flat spectrum).
    np.testing.assert_allclose(spectrum[excited], spectrum[excited][0], rtol=1e-9)


def crest_factor(table) -> float:
    values = np.array(table)
    return float(np.max(np.abs(values)) / np.sqrt(np.mean(values**2)))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_optimised_phases_lower_the_crest_factor(seed):
    drawn = crest_factor(
        excitation_table(controller(excitation_seed=seed, excitation_crest_optimised=False))
    )
    optimised = crest_factor(excitation_table(controller(excitation_seed=seed)))
    # A single sine has √2 ≈ 1.41; random phases give this multisine about 3-4.
    assert optimised < 0.9 * drawn and optimised < 2.7, (optimised, drawn)


def test_the_loop_adds_the_excitation_at_the_plant_input():
    scenario = load_scenario(overrides={"stage": {"duration_s": 0.4}, "controller": MULTISINE})
    trace = simulate(scenario.stage, scenario.controller)
    table = excitation_table(scenario.controller)
    assert list(trace.excitation_n) == [table[k % 2000] for k in range(4000)]
    # force_n is u_c + d: what is left is the law's own force, which stays within
    # its limit and is smooth where d is not (the slew limit sees u_c, not d).
    law = trace.force_n - trace.excitation_n
    assert np.max(np.abs(law)) <= scenario.controller.force_limit_n
    plain = load_scenario(overrides={"stage": {"duration_s": 0.4}})
    without = simulate(plain.stage, plain.controller)
    assert not np.array_equal(without.true_position_m, trace.true_position_m)


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        ({"excitation_max_hz": 6000.0}, "below the Nyquist frequency 5000 Hz"),
        ({"excitation_min_hz": 3000.0}, "must be above excitation_min_hz 3000.0"),
        ({"excitation_min_hz": 2.0}, "below the grid of a period of 2000 samples (5 Hz)"),
        ({"excitation_amplitude_n": 0.0}, "excitation_amplitude_n: value 0.0 must be > 0"),
    ],
)
def test_an_excitation_that_cannot_be_is_refused_with_the_value(overrides, needle):
    with pytest.raises(ConfigError) as info:
        controller(**overrides)
    assert needle in str(info.value)


def test_a_run_of_a_fraction_of_a_period_is_refused():
    with pytest.raises(ConfigError, match="does not divide the run's 2500 samples"):
        load_scenario(overrides={"stage": {"duration_s": 0.25}, "controller": MULTISINE})


def test_lines_on_the_reference_harmonics_are_left_out():
    # The reference's 2 and 5 Hz have a 1 Hz fundamental; on the 1/3 Hz grid of a 3 s
    # period, the lines on whole hertz would carry its harmonics (friction, ripple).
    params = load_scenario(
        overrides={
            "stage": {"duration_s": 6.0},
            "controller": {
                **MULTISINE,
                "excitation_period_samples": 30000,
                "excitation_min_hz": 1.0,
                "excitation_lines": 80,
                "reference_amplitudes_m": [4e-4, 1.5e-4],
            },
        }
    ).controller
    bins = excitation_bins(params)
    assert bins and all(b % 3 for b in bins)
    # On a 1 Hz grid every line is a harmonic: refused, with what to do.
    with pytest.raises(ConfigError, match="multiple of 3 reference periods"):
        excitation_bins(
            controller(
                excitation_period_samples=10000,
                excitation_min_hz=5.0,
                reference_amplitudes_m=[4e-4, 1.5e-4],
            )
        )
    # A reference of amplitude 0 leaves every line in.
    assert len(excitation_bins(controller())) == 25


@pytest.mark.parametrize("period_samples", [5000, 15000, 25000])
def test_the_harmonics_come_from_the_reference_itself_not_from_its_bins(period_samples):
    """Issue 25, R3: the 5 Hz component is off the 2 Hz grid of a 5000-sample period, and
    the old code then dropped no line at all, though the 2 + 5 Hz reference repeats
    every second: its harmonics are on every whole hertz, every line of that grid."""
    params = load_scenario(
        overrides={
            # Two whole periods.
            "stage": {"duration_s": 2 * period_samples / 10_000.0},
            "controller": {
                **MULTISINE,
                "excitation_period_samples": period_samples,
                "excitation_min_hz": 3.0,
                "excitation_lines": 30,
                "reference_amplitudes_m": [4e-4, 1.5e-4],  # 2 and 5 Hz, the benchmark's
            },
        }
    ).controller
    grid_hz = 10_000.0 / period_samples
    whole_hz = [
        b for b in range(1, period_samples // 2) if abs(b * grid_hz - round(b * grid_hz)) < 1e-9
    ]
    if len(whole_hz) == period_samples // 2 - 1:  # every line of the grid: refused
        with pytest.raises(ConfigError, match="falls on a harmonic of the reference's 1 Hz"):
            excitation_bins(params)
        return
    bins = excitation_bins(params)
    assert bins and not set(bins) & set(whole_hz)


def test_realizations_follow_each_other_each_with_its_own_phases():
    # Three realizations of four periods: the table is all twelve periods, each
    # realization's periods the same, its lines those of one period, and its phases
    # those of seed + r (realization 0: the single-realization table itself).
    params = load_scenario(
        overrides={
            "stage": {"duration_s": 2.4},
            "controller": {
                **MULTISINE,
                "excitation_realizations": 3,
                "excitation_realization_periods": 4,
            },
        }
    ).controller
    n = params.excitation_period_samples
    table = np.array(excitation_table(params))
    assert len(table) == params.excitation_cycle_samples == 3 * 4 * n
    periods = table.reshape(12, n)
    single = np.array(excitation_table(controller()))
    assert np.array_equal(periods[0], single)
    bins = np.array(excitation_bins(params))
    for r in range(3):
        block = periods[4 * r : 4 * r + 4]
        assert np.array_equal(block, np.repeat(block[:1], 4, axis=0))
        spectrum = np.fft.rfft(block[0])
        off = np.ones(len(spectrum), bool)
        off[bins] = False
        assert np.max(np.abs(spectrum[off])) < 1e-9 * np.max(np.abs(spectrum))
    # Different phases: no two realizations alike; within each, the lines are of one
    # amplitude, and each has the peak asked for (its crest factor is its own).
    spectra = np.fft.rfft(periods[[0, 4, 8]], axis=1)[:, bins]
    for r in range(3):
        assert np.allclose(np.abs(spectra[r]), np.abs(spectra[r][0]), rtol=1e-9)
        assert np.max(np.abs(periods[4 * r])) == pytest.approx(params.excitation_amplitude_n)
    assert not np.allclose(np.angle(spectra[0]), np.angle(spectra[1]))


def test_extra_lines_are_added_on_the_grid_and_the_ramps_ripple_left_out():
    grid = 10_000 / 2000  # 5 Hz
    params = controller(excitation_extra_lines_hz=[251.0, 253.0, 0.0, 1001.2])
    bins = set(excitation_bins(params))
    assert {round(251 / grid), round(1001.2 / grid)} <= bins  # 250 Hz and 1000 Hz bins
    # A ramp at 25 mm/s over a 5 mm pitch: the ripple at 5 Hz and its harmonics up to
    # 4 per modelled harmonic (one): bins 1 to 4 are not excited.
    ramp = controller(reference_velocity_m_per_s=0.025, excitation_min_hz=5.0, excitation_lines=200)
    assert not set(excitation_bins(ramp)) & {1, 2, 3, 4}
    assert {5, 6} <= set(excitation_bins(ramp))
    with pytest.raises(ConfigError, match="excitation_extra_lines_hz"):
        controller(excitation_extra_lines_hz=[6000.0])


def test_the_ramp_is_in_the_reference_and_its_derivative():
    from precision_stage_ros.model.reference import reference_function

    evaluate = reference_function([1e-4], [3.0], 0.02, -0.05)
    for t in (0.0, 0.37, 2.5):
        q, v, a = evaluate(t)
        w = 2 * math.pi * 3.0
        assert q == pytest.approx(-0.05 + 0.02 * t + 1e-4 * math.sin(w * t), abs=1e-15)
        assert v == pytest.approx(0.02 + 1e-4 * w * math.cos(w * t), abs=1e-15)
        assert a == pytest.approx(-1e-4 * w * w * math.sin(w * t), abs=1e-12)
    # Without a ramp the reference is bit for bit what it was (the benchmark's).
    assert reference_function([4e-4], [2.0])(0.3) == reference_function([4e-4], [2.0], 0.0, 0.7)(
        0.3
    )

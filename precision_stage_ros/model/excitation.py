"""The excitation for frequency-response measurement: one period of a multisine.

d_k = a · Σ_l sin(2π n_l k / N + φ_l), k = 0 … N−1, repeated every N samples: the
lines n_l are bins of the period's FFT grid (f = n · f_s / N), so every whole
period holds a whole number of cycles of each and its DFT has d's power at those
bins only. ``a`` scales the sum to the peak the parameters ask for. The table is
computed once, with numpy's FFT (only when an excitation is on).
"""

from __future__ import annotations

import functools
import math
import random
from fractions import Fraction

from ..errors import ConfigError
from ..params.values import ControllerParams


def excitation_bins(params: ControllerParams) -> tuple[int, ...]:
    """The excited bins of the period's grid, ascending, each once."""
    n = params.excitation_period_samples
    lo, hi, count = params.excitation_min_hz, params.excitation_max_hz, params.excitation_lines
    grid = params.excitation_grid_hz
    if count == 1:
        wanted = [lo]
    else:
        ratio = (hi / lo) ** (1.0 / (count - 1))
        wanted = [lo * ratio**i for i in range(count)]
    wanted += [f for f in params.excitation_extra_lines_hz if f > 0.0]
    bins = {min(max(1, round(f / grid)), (n - 1) // 2) for f in wanted}
    # At constant velocity v the ripple is a force at v/p and its harmonics, on the
    # grid when v/p is (verify makes it so): lines there would read the ripple.
    bins -= set(ramp_ripple_bins(params))
    # A periodic reference on the same grid, through the loop's nonlinearities
    # (friction, ripple), puts its harmonics on every multiple of its fundamental:
    # deterministic, so the coherence would not show them, and an excited line there
    # would be measured wrong. Such lines are left out (a longer period puts lines
    # between the harmonics: three times the reference's period, and two in three
    # lines are free).
    fundamental = reference_fundamental_bin(params)
    if fundamental is not None:
        free = {b for b in bins if not is_reference_harmonic(b, fundamental)}
        if not free:
            raise ConfigError(
                f"every excitation line of a {n}-sample period ({grid:g} Hz apart) falls on "
                f"a harmonic of the reference's {float(fundamental) * grid:g} Hz fundamental: "
                "make excitation_period_samples a multiple of 3 reference periods"
            )
        bins = free
    return tuple(sorted(bins))


def reference_fundamental_bin(params: ControllerParams) -> Fraction | None:
    """The reference's fundamental in bins of the excitation's grid, exactly: the
    greatest common divisor of its components' frequencies over the grid's spacing (2
    and 5 Hz on a 2 Hz grid: 1 Hz, half a bin). None without a reference.

    Each frequency is read as the nearest fraction with a denominator up to 1000 (a
    parameter of 0.7 Hz is 7/10 Hz, not its binary double)."""
    components = [
        Fraction(f).limit_denominator(1000)
        for amplitude, f in zip(params.reference_amplitudes_m, params.reference_frequencies_hz)
        if amplitude != 0.0 and f > 0.0
    ]
    if not components:
        return None
    fundamental_hz = functools.reduce(fraction_gcd, components)
    # The grid is f_s / N: exact as a fraction of the two.
    grid_hz = Fraction(params.sample_rate_hz).limit_denominator(1000) / (
        params.excitation_period_samples
    )
    return fundamental_hz / grid_hz


def fraction_gcd(a: Fraction, b: Fraction) -> Fraction:
    """The greatest common divisor of two fractions (of frequencies: their fundamental)."""
    return Fraction(
        math.gcd(a.numerator * b.denominator, b.numerator * a.denominator),
        a.denominator * b.denominator,
    )


RIPPLE_ORDERS_PER_HARMONIC = 4


def ramp_ripple_bins(params: ControllerParams) -> tuple[int, ...]:
    """The bins of the ripple's force at the reference's constant velocity: j·v/p for j
    up to 4 per modelled harmonic (the plant's ripple at the ramp's velocity, and the
    products of its harmonics); none without a ramp."""
    v = abs(params.reference_velocity_m_per_s)
    if v == 0.0:
        return ()
    fundamental_bins = v / params.ripple_pitch_m / params.excitation_grid_hz
    orders = RIPPLE_ORDERS_PER_HARMONIC * max(1, params.ripple_harmonics)
    return tuple(sorted({round(j * fundamental_bins) for j in range(1, orders + 1)} - {0}))


def is_reference_harmonic(bin_: int, fundamental: Fraction | None) -> bool:
    """Whether the bin's frequency is a whole multiple of the reference's fundamental."""
    return fundamental is not None and (bin_ / fundamental).denominator == 1


def excitation_lines_hz(params: ControllerParams) -> tuple[float, ...]:
    """The excited frequencies (on the grid)."""
    return tuple(b * params.excitation_grid_hz for b in excitation_bins(params))


def excitation_phases(
    params: ControllerParams, lines: int, *, realization: int = 0
) -> tuple[float, ...]:
    """Random phases, uniform in [0, 2π), from ``excitation_seed`` (+ the realization)."""
    rng = random.Random(params.excitation_seed + realization)
    return tuple(rng.uniform(0.0, 2.0 * math.pi) for _ in range(lines))


def excitation_table(params: ControllerParams) -> tuple[float, ...]:
    """d over one period (N samples), its peak |d| = excitation_amplitude_n; with
    realizations, over all of them one after another (each repeated for its periods),
    which is the table's period then."""
    bins = excitation_bins(params)
    realizations = params.excitation_realizations
    table: tuple[float, ...] = ()
    for r in range(realizations):
        # Cached: a controller rebuilds its constants on every parameter change.
        one = _table(
            params.excitation_period_samples,
            bins,
            excitation_phases(params, len(bins), realization=r),
            params.excitation_amplitude_n,
            params.excitation_crest_optimised,
        )
        if realizations == 1:
            return one
        table += one * params.excitation_realization_periods
    return table


CREST_ROUNDS = 100
CLIP_RMS = 1.4


@functools.lru_cache(maxsize=8)
def _table(
    n: int, bins: tuple[int, ...], phases: tuple[float, ...], amplitude_n: float, optimise: bool
) -> tuple[float, ...]:
    import numpy as np  # only with an excitation: simulate's start-up stays numpy-free

    index = np.array(bins)
    spectrum = np.zeros(n // 2 + 1, dtype=complex)
    # A line of unit amplitude sin(2π b k / N + φ) is −j e^(jφ) N/2 in the rfft.
    spectrum[index] = -0.5j * n * np.exp(1j * np.array(phases))
    signal = np.fft.irfft(spectrum, n)
    if optimise:
        # Clip at 1.4 RMS, keep the lines' phases, restore their amplitudes (Van der
        # Ouderaa's iteration). Measured for 25 log-spaced lines: the crest factor
        # falls from 2.9-4.0 to 2.3-2.6.
        for _ in range(CREST_ROUNDS):
            limit = CLIP_RMS * np.sqrt(np.mean(signal**2))
            clipped = np.fft.rfft(np.clip(signal, -limit, limit))
            spectrum[index] = 0.5 * n * clipped[index] / np.abs(clipped[index])
            signal = np.fft.irfft(spectrum, n)
    return tuple((amplitude_n / np.max(np.abs(signal)) * signal).tolist())

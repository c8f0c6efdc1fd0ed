"""Long logs, a window at a time: a log that fits both ways has the same figures read
whole and read in windows (analyze, replay, frf), the windows partition the log's
messages, and the accumulators behind them give what they claim from first
principles (Welch's spectrum of a known sine, percentiles of a known series)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from precision_stage_ros.analysis import frf, logs
from precision_stage_ros.analysis.accumulate import ErrorSpectrum, LineFit, Quantiles
from precision_stage_ros.app.cli import main
from precision_stage_ros.evaluate.simulation import simulate
from precision_stage_ros.io.mcap_log import reader_windows
from precision_stage_ros.io.mcap_reader import McapReader
from precision_stage_ros.io.offline_log import write_simulation_log
from precision_stage_ros.params.config import load_scenario
from precision_stage_ros.params.modes import ControlMode

from ..analysis_helpers import analyze_both_ways, replay_both_ways

REPO = Path(__file__).resolve().parents[2]
WINDOW = 40_000  # messages: a 6 s simulated log (about 360 000 of them) in 10 windows


@pytest.fixture(scope="module")
def long_log(tmp_path_factory) -> Path:
    """A 6 s benchmark run, written as `simulate --mcap` writes it (cheap: no ROS)."""
    scenario = load_scenario(overrides={"stage": {"duration_s": 6.0}})
    path = tmp_path_factory.mktemp("long") / "adaptive.mcap"
    write_simulation_log(
        path, scenario, simulate(scenario.stage, scenario.controller, record_estimates=True)
    )
    return path


def test_the_windows_partition_the_log(long_log):
    """Every message in exactly one window, in file order within its channel."""
    with McapReader(long_log) as reader:
        whole = reader.messages_by_channel()
        windows = reader_windows(reader, WINDOW)
        assert windows is not None and len(windows) >= 9
        assert reader.message_count() == sum(len(m) for m in whole.values())
        parts = [reader.messages_by_channel(w) for w in windows]
    for channel, messages in whole.items():
        times = np.concatenate([p[channel].log_ns for p in parts if channel in p])
        assert np.array_equal(times, messages.log_ns)
        rows = [p[channel].as_bytes() for p in parts if channel in p]
        assert [b for part in rows for b in part] == messages.as_bytes()


def test_analyze_in_windows_equals_analyze_whole(long_log):
    whole, windowed = analyze_both_ways(long_log, WINDOW)
    assert windowed["read_in_windows"] >= 9
    assert windowed["spectrum_method"] == whole["spectrum_method"] == "whole record"
    # The benchmark's digits, either way.
    assert f"{windowed['rms_error_um']:.3f}" == f"{whole['rms_error_um']:.3f}"


def test_replay_in_windows_equals_replay_whole(long_log):
    whole = replay_both_ways(long_log, WINDOW)
    assert whole.samples == 60_000 and whole.max_command_difference_n == 0.0


def test_the_commands_read_a_long_log_in_windows(long_log, monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(logs, "WINDOW_MESSAGES", WINDOW)
    with McapReader(long_log) as reader:
        windows = len(reader_windows(reader, WINDOW))
    assert main(["analyze", str(long_log), "--json"]) == 0
    out = capsys.readouterr().out
    assert f'"read_in_windows": {windows}' in out
    assert main(["replay", str(long_log)]) == 0
    assert "replayed 60000 samples" in capsys.readouterr().out
    assert main(["check", str(long_log), "--spec", str(REPO / "config" / "acceptance.yaml")]) == 0
    # --csv needs every sample: the log is read whole, and the user is told.
    csv = tmp_path / "rows.csv"
    assert main(["analyze", str(long_log), "--csv", str(csv)]) == 0
    assert "read whole" in capsys.readouterr().err
    assert sum(1 for _ in csv.open()) == 60_001


def test_frf_in_windows_equals_frf_whole(tmp_path, monkeypatch):
    scenario = load_scenario(
        REPO / "config" / "flexible_stage.yaml", overrides={"stage": {"duration_s": 21.0}}
    ).with_mode(ControlMode.FIXED)
    path = tmp_path / "excited.mcap"
    write_simulation_log(
        path, scenario, simulate(scenario.stage, scenario.controller, record_estimates=True)
    )
    whole = frf.measure_frf(path)
    monkeypatch.setattr(logs, "WINDOW_MESSAGES", 100_000)
    with McapReader(path) as reader:
        assert len(reader_windows(reader, 100_000)) >= 9
    windowed = frf.measure_frf(path)
    assert windowed.periods == whole.periods
    for name, response in whole.responses.items():
        assert np.allclose(windowed.responses[name], response, rtol=1e-12, atol=0), name
    # The margins too, known or not (this log, the shipped example's, does not resolve
    # them all: issue 26), and for the same reasons.
    assert windowed.margins.unknown == whole.margins.unknown
    for name in ("gain_margin_db", "phase_margin_deg", "sensitivity_peak_db"):
        assert getattr(windowed.margins, name) == pytest.approx(
            getattr(whole.margins, name), nan_ok=True
        )
    assert np.array_equal(windowed.trusted, whole.trusted)
    assert np.allclose(windowed.distortion_db, whole.distortion_db, rtol=1e-9, equal_nan=True)


def test_welch_gives_a_sines_amplitude_and_parseval():
    """A sine on a bin of Welch's segment: one line of its RMS amplitude, and the
    cumulative amplitude ends at the RMS of the samples covered."""
    dt, segment, amplitude = 1e-4, 1024, 3e-6
    f_hz = 37 / (segment * dt)  # bin 37 exactly
    t = np.arange(50 * segment) * dt
    e = amplitude * np.sin(2 * math.pi * f_hz * t + 0.3)
    spectrum = ErrorSpectrum(dt, whole_limit=4 * segment, segment=segment)
    for part in np.array_split(e, 7):  # parts that do not fall on segment boundaries
        spectrum.add(part)
    result = spectrum.result()
    assert result.method == "Welch, 50 segments of 1024 samples"
    peak = int(np.argmax(result.amplitude_um))
    assert result.frequency_hz[peak] == pytest.approx(f_hz)
    assert result.amplitude_um[peak] == pytest.approx(1e6 * amplitude / math.sqrt(2), rel=1e-9)
    assert result.cas_um[-1] == pytest.approx(1e6 * math.sqrt(np.mean(e**2)), rel=1e-9)
    assert result.cas_50_hz == pytest.approx(f_hz)


def test_a_line_fit_over_parts_is_the_fit_over_the_whole():
    rng = np.random.default_rng(3)
    t = np.arange(20_000) * 1e-4
    e = 2e-6 * np.sin(2 * math.pi * 73.0 * t + 1.0) + 1e-7 * rng.standard_normal(t.size)
    whole, parts = LineFit(73.0), LineFit(73.0)
    whole.add(t, e)
    for a, b in zip(np.array_split(t, 9), np.array_split(e, 9)):
        parts.add(a, b)
    assert parts.amplitude == pytest.approx(whole.amplitude, rel=1e-12)
    assert whole.amplitude == pytest.approx(2e-6, rel=1e-3)


def test_a_line_fit_of_instants_seen_before_is_the_fit_made_afresh():
    """A sweep's runs share their instants, so the sines of them are kept (accumulate.
    _basis); another run's error at the same instants, or other instants of the same
    length, fit as an independent least-squares fit does, to the bit."""
    rng = np.random.default_rng(5)
    t = np.arange(5_000) * 1e-4
    shifted = t + 1e-4  # as many instants, other ones
    inside = t.copy()
    inside[1234] += 0.5e-4  # the same ends and length, another instant inside
    for instants in (t, t, shifted, t, inside, t):
        e = 3e-6 * np.sin(2 * math.pi * 41.0 * instants + rng.uniform(0, 6))
        e += 1e-7 * rng.standard_normal(instants.size)
        fit = LineFit(41.0)
        fit.add(instants, e)
        w = 2 * math.pi * 41.0 * instants
        design = np.column_stack([np.sin(w), np.cos(w), np.ones_like(instants)])
        gram, rhs = design.T @ design, design.T @ e
        coef = np.linalg.solve(gram, rhs)
        assert fit.amplitude == pytest.approx(math.hypot(coef[0], coef[1]), rel=1e-9)
        afresh = LineFit(41.0, keep_basis=False)
        afresh.add(instants, e)
        assert fit.amplitude == afresh.amplitude  # the kept sines are the same numbers


def test_quantiles_of_a_known_series():
    values = np.arange(1, 100_001, dtype=float) * 0.01  # 0.01 .. 1000 us, uniform
    k = np.arange(values.size)
    q = Quantiles()
    for part in np.array_split(np.arange(values.size), 13):
        q.add(k[part], values[part], period_us=100.0)
    for p in (50.0, 99.0, 99.9):
        assert q.percentile(p) == pytest.approx(np.percentile(values, p), rel=2e-4)
    assert q.max_value == 1000.0 and q.max_at == values.size - 1
    assert q.over == int(np.count_nonzero(values > 100.0))


def test_timing_percentiles_switch_from_exact_to_the_histogram(monkeypatch):
    from precision_stage_ros.analysis import timing

    rng = np.random.default_rng(3)
    values = rng.lognormal(mean=3.0, sigma=0.5, size=60_000)  # µs, a skewed spread
    k = np.arange(values.size)
    kept, binned = (timing._FigureTotals("compute", "compute_us", 100.0) for _ in range(2))
    monkeypatch.setattr(timing, "EXACT_TIMING_SAMPLES", 25_000)
    for part in np.array_split(k, 3):  # the second part passes the limit
        binned.add(k[part], values[part])
    monkeypatch.setattr(timing, "EXACT_TIMING_SAMPLES", values.size)
    for part in np.array_split(k, 3):
        kept.add(k[part], values[part])
    exact, histogram = kept.figure(), binned.figure()
    assert exact.p99_us == np.percentile(values, 99.0) and exact.values_us.size == values.size
    # Every sample counted once, whichever part it came in.
    assert histogram.samples == values.size and histogram.values_us.size == 0
    for name in ("median_us", "p99_us", "p999_us"):
        assert getattr(histogram, name) == pytest.approx(getattr(exact, name), rel=2e-4)
    assert histogram.max_us == exact.max_us and histogram.worst_sample == exact.worst_sample
    assert histogram.over_period == exact.over_period


def test_a_damaged_long_log_is_read_whole_and_says_what_is_lost(long_log, tmp_path, capsys):
    """A long log with a damaged chunk: no windows over data that cannot be trusted.
    Without --skip-damaged it is one error line; with it, the rest is read whole and
    the figures say what the damage took."""
    from mcap.reader import make_reader

    from precision_stage_ros.analysis.report import analyze
    from precision_stage_ros.errors import LogError

    with open(long_log, "rb") as f:
        chunks = sorted(
            make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset
        )
    middle = chunks[len(chunks) // 2]
    bad = tmp_path / "bad.mcap"
    data = bytearray(long_log.read_bytes())
    data[middle.chunk_start_offset + middle.chunk_length // 2] ^= 0x55
    bad.write_bytes(bytes(data))

    with pytest.raises(LogError, match="is damaged: chunk"):
        analyze(bad, window_messages=WINDOW)
    a = analyze(bad, window_messages=WINDOW, allow_damage=True)
    assert a.windows == 1 and len(a.damage) == 1
    assert 0 < a.samples < 60_000
    assert any("damaged" in reason for reason in a.cut_short)
    # Every sample the damage left is counted, and the answer it took with it (its
    # state survived in the next chunk) is not blamed on the transport alone.
    assert f"/stage/encoder holds {a.samples} of the scenario's 60000 samples" in a.cut_short
    missing = [r for r in a.cut_short if "answers the stage applied are missing" in r]
    assert a.unlogged_answers > 0 and len(missing) == 1 and "damaged part" in missing[0]
    assert main(["analyze", str(bad), "--json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "--skip-damaged" in err


def test_replay_set_of_a_long_log_is_one_pass_with_the_figures_of_a_whole_read(
    long_log, monkeypatch, capsys
):
    """`replay --set` replays a long log and scores it in the same pass over its
    windows; the document is the whole read's, but for the last bits of the sums."""
    import json

    argv = ["replay", str(long_log), "--json", "--set", "controller.ks_n_s_per_m=80.0"]
    assert main(argv) == 0
    whole = json.loads(capsys.readouterr().out)
    monkeypatch.setattr(logs, "WINDOW_MESSAGES", WINDOW)
    reads = []
    real_read = logs.read_log
    monkeypatch.setattr(logs, "read_log", lambda *a, **k: reads.append(k) or real_read(*a, **k))
    assert main(argv) == 0
    windowed = json.loads(capsys.readouterr().out)
    with McapReader(long_log) as reader:
        windows = len(reader_windows(reader, WINDOW))
    # The parameters first, then each window once.
    assert len(reads) == windows + 1 and all("window" in k for k in reads)
    for key in ("samples", "max_command_difference_n", "max_estimate_difference",
                "controller_starts", "cut_short", "damage"):  # fmt: skip
        assert windowed[key] == whole[key], key
    assert whole["samples"] == 60_000 and whole["max_command_difference_n"] == 0.0
    for part in ("logged", "what_if"):
        assert windowed[part].keys() == whole[part].keys()
        for key, value in whole[part].items():
            expected = pytest.approx(value, rel=1e-9) if value is not None else None
            assert windowed[part][key] == expected, (part, key)
    assert whole["what_if"] != whole["logged"]

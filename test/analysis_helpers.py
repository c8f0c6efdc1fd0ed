"""Helpers for the tests that compare a log read whole with the same log read in
windows (as a long log is read)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from precision_stage_ros.analysis.logs import WindowedLog, open_run
from precision_stage_ros.analysis.replay import ReplayResult, replay_controller, replay_windows
from precision_stage_ros.analysis.report import analyze, analyze_run
from precision_stage_ros.io.mcap_reader import McapReader


def assert_same_analysis(whole: dict, windowed: dict) -> None:
    """analyze's --json of one log read whole and read in windows: the same account,
    the sums equal but for their last bits (added window by window)."""
    assert windowed.pop("read_in_windows") > 1 and whole.pop("read_in_windows") == 1
    assert set(windowed) == set(whole)
    for key, value in whole.items():
        other = windowed[key]
        if isinstance(value, float):
            assert other == pytest.approx(value, rel=1e-9, abs=1e-12, nan_ok=True), key
        elif key == "spectral_lines":
            for a, b in zip(value, other):
                assert b["amplitude_um"] == pytest.approx(
                    a["amplitude_um"], rel=1e-9, nan_ok=True
                ), a
        elif key == "error_vs_phase":
            assert other["phase"] == value["phase"]
            assert np.allclose(other["mean_error_um"], value["mean_error_um"], equal_nan=True)
        elif key == "acceptance_figures":
            assert other == pytest.approx(value, rel=1e-9, nan_ok=True), key
        elif key == "identifiability" and value is not None:
            # Sums over windows add in another order: equal to rounding, verdicts exact.
            for name, figures in value["estimates"].items():
                got = other["estimates"][name]
                assert got["verdict"] == figures["verdict"], name
                assert got["at_bound"] == figures["at_bound"], name
                assert got["settled_at_s"] == figures["settled_at_s"], name
                for figure in ("share", "time_constants", "crb_std"):
                    assert got[figure] == pytest.approx(figures[figure], rel=1e-6, abs=1e-12)
            assert other["eigenvalues"] == pytest.approx(value["eigenvalues"], rel=1e-6, abs=1e-15)
        else:
            assert other == value, key


def analyze_both_ways(log: Path, window_messages: int, **options) -> tuple[dict, dict]:
    """(whole, windowed) analyze --json documents of ``log``, checked to agree."""
    whole = analyze_run(open_run(log), **options).as_dict()
    windowed = analyze(log, window_messages=window_messages, **options).as_dict()
    assert_same_analysis(dict(whole), dict(windowed))
    return whole, windowed


def replay_both_ways(log: Path, window_messages: int) -> ReplayResult:
    """replay of ``log`` read whole, checked to equal its replay in windows."""
    whole = replay_controller(open_run(log))
    with McapReader(log) as reader:
        windowed_log = WindowedLog.open(log, reader, window_messages)
        assert windowed_log is not None and len(windowed_log.windows) > 1
        windowed = replay_windows(windowed_log)
    assert windowed == whole
    return whole

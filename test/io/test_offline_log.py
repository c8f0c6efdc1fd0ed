"""The offline log (io/offline_log.py): written a block of samples at a time, it is the
same file whatever the block (and the per-message path's, test_mcap_writer.py)."""

from __future__ import annotations

import pytest

from precision_stage_ros.evaluate.simulation import simulate
from precision_stage_ros.io import offline_log
from precision_stage_ros.io.mcap_log import read_log
from precision_stage_ros.params.config import load_scenario
from precision_stage_ros.params.modes import ControlMode


@pytest.mark.parametrize("block", [1, 7, 1000])
def test_the_block_of_samples_changes_no_byte(tmp_path, monkeypatch, block):
    scenario = load_scenario(overrides={"stage": {"duration_s": 0.05}}).with_mode(
        ControlMode.ADAPTIVE
    )
    trace = simulate(scenario.stage, scenario.controller, record_estimates=True)
    (tmp_path / "whole").mkdir()
    (tmp_path / "blocks").mkdir()
    whole, blocks = tmp_path / "whole/run.mcap", tmp_path / "blocks/run.mcap"
    offline_log.write_simulation_log(whole, scenario, trace, chunk_size_bytes=4096)
    monkeypatch.setattr(offline_log, "_BLOCK_SAMPLES", block)
    offline_log.write_simulation_log(blocks, scenario, trace, chunk_size_bytes=4096)
    assert blocks.read_bytes() == whole.read_bytes()
    # And it is a whole run: every sample.
    run = read_log(blocks)
    assert run.counts["/stage/encoder"] == len(trace.time_s) == 500

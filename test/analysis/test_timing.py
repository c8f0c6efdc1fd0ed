"""analyze's timing figures tell the truth of a log whose timing is partial: each figure
says how many samples it covers, and the figures are those samples' (offline: a
simulated log with timing records written beside its data)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mcap.reader import make_reader

from precision_stage_ros.analysis.report import analyze
from precision_stage_ros.analysis.report_text import format_analysis
from precision_stage_ros.app.cli import main
from precision_stage_ros.io.mcap_log_writer import McapLogWriter
from precision_stage_ros.io.messages import (
    ControllerTimingRecord,
    StageTimingRecord,
    message_shapes,
)
from precision_stage_ros.io.topics import CONTROLLER_TIMING, STAGE_TIMING, TYPES

N = 20_000
DT_NS = 100_000


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("timing") / "run.mcap"
    assert main(["simulate", "--mode", "adaptive", "--mcap", str(path)]) == 0
    return path


def with_timing(src, dst, stage_samples, controller_samples, applied=None):
    """``src`` with timing records for the given samples: round trip 100 + k % 300 us,
    compute 10 + k % 50 us; ``applied`` (paced runs) the sample each one applied."""
    shapes = message_shapes(())
    writer = McapLogWriter(dst)
    channels: dict[str, int] = {}
    with open(src, "rb") as f:
        reader = make_reader(f)
        for record in reader.iter_metadata():
            if record.name != "rosbag2":
                writer.add_metadata(record.name, record.metadata)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic not in channels:
                channels[channel.topic] = writer.add_topic(channel.topic, schema.name)
            writer.write(channels[channel.topic], message.log_time, message.data)
    stage = writer.add_topic(STAGE_TIMING, TYPES[STAGE_TIMING])
    controller = writer.add_topic(CONTROLLER_TIMING, TYPES[CONTROLLER_TIMING])
    for k in stage_samples:
        late, source = (math.nan, k) if applied is None else (5.0, applied[k])
        record = StageTimingRecord(k, 100.0 + k % 300, 2.0, late, source)
        writer.write(stage, k * DT_NS, shapes.stage_timing(k * DT_NS, record.vector()))
    for k in controller_samples:
        record = ControllerTimingRecord(k, 10.0 + k % 50, 30.0)
        writer.write(controller, k * DT_NS, shapes.controller_timing(k * DT_NS, record.vector()))
    writer.close()


def test_a_partial_timing_is_counted_as_partial(sim_log, tmp_path):
    log = tmp_path / "partial.mcap"
    kept = [k for k in range(N) if not 5_000 <= k < 5_900]  # 900 samples' timing lost
    with_timing(sim_log, log, range(N), kept)
    result = analyze(log)
    assert result.timing is not None
    compute = result.timing.figures["compute_us"]
    round_trip = result.timing.figures["round_trip_us"]
    assert compute.samples == N - 900 and round_trip.samples == N
    values = np.array([10.0 + k % 50 for k in kept])
    assert compute.median_us == float(np.median(values)) and compute.max_us == 59.0
    # 100 us is the period: the round trips of 100 + k % 300 > 100 are over it.
    assert round_trip.over_period == pytest.approx(np.mean([(k % 300) > 0 for k in range(N)]))
    text = format_analysis(result)
    assert f"{N - 900} samples)" in text and f"{N} samples)" in text
    assert result.timing.delay is None  # lock-step: no release schedule


def test_a_paced_logs_delays_are_counted(sim_log, tmp_path):
    log = tmp_path / "paced.mcap"
    # Every 10th sample's command came one sample late, every 100th none came.
    applied = {k: (-1 if k % 100 == 0 else k - 1 if k % 10 == 0 else k) for k in range(N)}
    with_timing(sim_log, log, range(N), range(N), applied)
    delay = analyze(log).timing.delay
    assert delay is not None and delay.samples == N
    assert delay.none == N // 100
    assert delay.by_delay[1] == N // 10 - N // 100
    assert delay.by_delay[0] == N - N // 10
    assert delay.deadline_misses == N // 10

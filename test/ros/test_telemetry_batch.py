"""The lean profile (telemetry_batch_samples > 1): the same log as the per-sample
contract, message for message, and analyze tells the same truth of it; a stopped
run still logs every sample it sent."""

from __future__ import annotations

import signal
import subprocess
from dataclasses import replace

import pytest

pytest.importorskip("rclpy")

from mcap.reader import make_reader

from precision_stage_ros.analysis.logs import read_log
from precision_stage_ros.analysis.report import analyze
from precision_stage_ros.analysis.report_text import format_analysis
from precision_stage_ros.io.topics import PER_SAMPLE_TOPICS

from .conftest import Nodes

pytestmark = pytest.mark.ros  # starts ROS 2 node processes

# Not what the nodes say about themselves (their parameters differ by the batch size,
# their /rosout lines by wall time): the run's data.
DATA_TOPICS = (*PER_SAMPLE_TOPICS, "/stage/done")


def messages(path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    with open(path, "rb") as handle:
        for _, channel, message in make_reader(handle).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, message.data))
    return out


def run(nodes: Nodes, log, stage: dict, controller: dict) -> None:
    nodes.start(f"logger {log.name}", "logger", {"output_path": str(log)}, stderr=subprocess.PIPE)
    nodes.start(f"controller {log.name}", "controller", controller, stderr=subprocess.PIPE)
    nodes.start(
        f"stage {log.name}",
        "stage",
        {"duration_s": 0.0503, **stage},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    for name, proc in list(nodes.procs.items()):
        if name.endswith(log.name):
            assert proc.wait(timeout=120) == 0, (name, proc.stderr.read().decode()[-2000:])


def test_a_batched_run_logs_what_the_per_sample_contract_logs(tmp_path, nodes):
    # 503 samples in batches of 7: the last batch is partial (6 samples), and goes
    # out at the end of the run all the same. The stage also looks for its commands
    # before it blocks (command_spin_us), and the controller for its samples
    # (encoder_spin_us): a matter of speed, not of results.
    per_sample, batched = tmp_path / "per_sample.mcap", tmp_path / "batched.mcap"
    run(nodes, per_sample, {}, {})
    lean = {"telemetry_batch_samples": 7}
    run(nodes, batched, {**lean, "command_spin_us": 500.0}, {**lean, "encoder_spin_us": 500.0})
    expected, got = messages(per_sample), messages(batched)
    for topic in DATA_TOPICS:
        # In order, with the log times (the stamps) the per-sample contract gives.
        assert got[topic] == expected[topic], topic
    assert len(got["/stage/state"]) == len(got["/controller/status"]) == 503
    # No channel of the batches themselves: their entries are on their own topics.
    assert not any(topic.endswith("/telemetry") for topic in got)
    # And analyze says the same of both: a complete run, the same figures.
    plain, lean_result = analyze(per_sample), analyze(batched)
    assert lean_result.complete and not lean_result.cut_short, format_analysis(lean_result)
    # The same text but for the execution times (wall clock: another run's); both timed
    # every sample.
    # (and /diagnostics, 1 Hz of wall clock: 2 reports in one run, 4 in the other)
    wall = {"timing": None, "diagnostics": {}, "diagnostic_notes": {}}
    assert format_analysis(replace(lean_result, **wall)).replace(
        str(batched), "LOG"
    ) == format_analysis(replace(plain, **wall)).replace(str(per_sample), "LOG")
    for result in (plain, lean_result):
        assert result.timing is not None
        assert {f.samples for f in result.timing.figures.values()} == {503}
    assert lean_result.stage_samples == plain.stage_samples == 503
    assert read_log(batched).parameters("stage")["telemetry_batch_samples"] == 7


@pytest.mark.fastdds_defaults
def test_a_batched_run_stopped_mid_run_logs_every_sample_it_sent(tmp_path, nodes):
    # The stage also looks for its commands before it blocks, and the controller for
    # its samples: a node that finds its data without waiting must still notice the
    # signal.
    log = tmp_path / "run.mcap"
    lean = {"telemetry_batch_samples": 100}
    nodes.start("logger", "logger", {"output_path": str(log)}, stderr=subprocess.PIPE)
    nodes.start(
        "controller", "controller", {**lean, "encoder_spin_us": 1000.0}, stderr=subprocess.PIPE
    )
    nodes.start(
        "stage",
        "stage",
        {"duration_s": 5.0, "command_spin_us": 1000.0, **lean},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert nodes.progress()["progress"] > 0
    for proc in nodes.procs.values():
        proc.send_signal(signal.SIGINT)
    codes = {name: proc.wait(timeout=30) for name, proc in nodes.procs.items()}
    assert codes == {"logger": 0, "controller": 0, "stage": 0}, {
        name: proc.stderr.read().decode()[-500:] for name, proc in nodes.procs.items()
    }
    counts = read_log(log).counts
    # The batches not yet full went out on the stop: the stage's state of every
    # sample it applied (the encoder sample it had measured when the signal came
    # may be unanswered), the controller's status and estimates of every answer.
    assert counts["/stage/encoder"] - counts["/stage/state"] in (0, 1), counts
    assert counts["/clock"] == counts["/stage/encoder"], counts
    assert counts["/controller/status"] == counts["/controller/estimates"]
    assert counts["/controller/status"] == counts["/controller/command"], counts
    result = analyze(log)
    text = format_analysis(result)
    assert result.stage_samples == counts["/stage/state"] < 50_000, text
    assert any("interrupted" in reason for reason in result.cut_short), text

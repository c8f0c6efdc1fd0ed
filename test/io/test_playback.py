"""What play publishes and when, without ROS: selection, names, QoS, pacing, bad input."""

from __future__ import annotations

import pytest

from precision_stage_ros.errors import ConfigError, LogError
from precision_stage_ros.evaluate.simulation import simulate
from precision_stage_ros.io.offline_log import write_simulation_log
from precision_stage_ros.io.playback import (
    Pacer,
    Qos,
    check_rate,
    load_playback,
    parse_offered_qos,
    parse_remaps,
)
from precision_stage_ros.io.topics import PER_SAMPLE_TOPICS
from precision_stage_ros.params.config import load_scenario
from precision_stage_ros.params.modes import ControlMode


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    scenario = load_scenario(overrides={"stage": {"duration_s": 0.02}}).with_mode(
        ControlMode.ADAPTIVE
    )
    trace = simulate(scenario.stage, scenario.controller, record_estimates=True)
    path = tmp_path_factory.mktemp("play") / "short.mcap"
    write_simulation_log(path, scenario, trace)
    return path


def test_every_message_in_log_time_order_with_its_qos(log):
    playback = load_playback(log)
    assert playback.counts() == {**dict.fromkeys(PER_SAMPLE_TOPICS, 200), "/stage/done": 1}
    times = [t for t, _, _ in playback.messages]
    assert times == sorted(times)
    assert playback.outlets["/stage/encoder"].qos == Qos(
        "keep_last", 20_000, "reliable", "volatile"
    )
    assert playback.outlets["/stage/done"].qos.durability == "transient_local"
    assert playback.outlets["/stage/encoder"].type_name == "sensor_msgs/msg/JointState"


def test_topics_exclude_remap_and_namespace(log):
    playback = load_playback(
        log,
        topics=["/clock", "/stage/encoder"],
        remaps={"/stage/encoder": "/bench/encoder"},
        namespace="/axis2",
    )
    assert {o.recorded_topic: o.topic for o in playback.outlets.values()} == {
        "/clock": "/clock",  # /clock is global
        "/stage/encoder": "/axis2/bench/encoder",
    }
    assert "/stage/state" not in load_playback(log, exclude=["/stage/state"]).outlets


def test_start_offset_and_duration_cut_by_log_time(log):
    playback = load_playback(log, start_offset_s=0.005, duration_s=0.005)
    times = {t for t, _, _ in playback.messages}
    # 10 kHz: 0.1 ms per sample; [5 ms, 10 ms] holds samples 50..100.
    assert min(times) == 5_000_000 and max(times) == 10_000_000 and len(times) == 51


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"topics": ["/nope"]}, "--topics: '/nope' is not a topic"),
        ({"exclude": ["/nope"]}, "--exclude: '/nope' is not a topic"),
        ({"remaps": {"/nope": "/x"}}, "--remap: '/nope' is not a topic"),
        ({"start_offset_s": 5.0}, "past the end of the log"),
        ({"start_offset_s": -1.0}, "must be >= 0"),
        ({"duration_s": 0.0}, "must be > 0"),
        ({"namespace": "axis"}, "must start with /"),
        # Two streams on one topic: of two types ROS cannot publish them (issue 25, R4).
        ({"remaps": {"/stage/state": "/clock"}}, "would both be played on /clock"),
        ({"remaps": {"/stage/state": "/stage/encoder"}}, "would both be played on"),
    ],
)
def test_bad_input_is_named(log, kwargs, needle):
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(")):
        load_playback(log, **kwargs)


def test_a_file_that_is_not_mcap(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_bytes(b"not an mcap file at all")
    with pytest.raises(LogError, match="is not an MCAP file"):
        load_playback(path)


@pytest.mark.parametrize("rate", [0.0, -1.0, 0.05, 101.0, float("nan")])
def test_rates_outside_the_range_are_refused(rate):
    with pytest.raises(ConfigError, match="--rate"):
        check_rate(rate)


@pytest.mark.parametrize("item", ["/a", "/a:=", ":=/b", "a:=/b"])
def test_bad_remaps(item):
    with pytest.raises(ConfigError, match="--remap"):
        parse_remaps([item])


def test_qos_from_rosbag2_names_and_numbers():
    names = "- history: keep_last\n  depth: 5\n  reliability: best_effort\n  durability: volatile\n"
    assert parse_offered_qos(names) == Qos("keep_last", 5, "best_effort", "volatile")
    numbers = "- history: 1\n  depth: 7\n  reliability: 1\n  durability: 1\n"
    assert parse_offered_qos(numbers) == Qos("keep_last", 7, "reliable", "transient_local")
    assert parse_offered_qos("") == Qos() and parse_offered_qos("::: not yaml") == Qos()


def test_the_pacer_maps_log_time_at_the_rate_and_leaves_pauses_out():
    pacer = Pacer(log_start_ns=1_000_000_000, wall_start_s=100.0, rate=2.0)
    assert pacer.due_s(1_000_000_000) == 100.0
    assert pacer.due_s(3_000_000_000) == 101.0  # 2 s of log at 2x: 1 s of wall
    pacer.pause(100.5)
    pacer.resume(103.5)  # paused for 3 s
    assert pacer.due_s(3_000_000_000) == 104.0
    assert Pacer(0, 7.0, None).due_s(10**12) == 7.0  # as fast as possible

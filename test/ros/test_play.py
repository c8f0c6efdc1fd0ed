"""play puts a log back on the ROS graph: a logger recording it writes the same
messages, byte for byte and in order, per topic."""

from __future__ import annotations

import json
import signal
import struct
import subprocess
import sys
import time

import pytest

pytest.importorskip("rclpy")

from mcap.reader import make_reader

from precision_stage_ros.evaluate.simulation import simulate
from precision_stage_ros.io.offline_log import write_simulation_log
from precision_stage_ros.params.config import load_scenario
from precision_stage_ros.params.modes import ControlMode

pytestmark = pytest.mark.ros  # starts ROS 2 node processes


@pytest.fixture(scope="module")
def short_log(tmp_path_factory):
    scenario = load_scenario(overrides={"stage": {"duration_s": 0.05}}).with_mode(
        ControlMode.ADAPTIVE
    )
    trace = simulate(scenario.stage, scenario.controller, record_estimates=True)
    path = tmp_path_factory.mktemp("play") / "recorded.mcap"
    write_simulation_log(path, scenario, trace)
    return path


def messages(path, topics=None):
    out: dict[str, list[bytes]] = {}
    with open(path, "rb") as handle:
        for _, channel, message in make_reader(handle).iter_messages(log_time_order=False):
            if topics is None or channel.topic in topics:
                out.setdefault(channel.topic, []).append(message.data)
    return out


def play(nodes, *argv):
    """Run play to its end; tracked by ``nodes``, so that teardown stops it (and
    removes its DDS files) if it does not end."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "precision_stage_ros", "play", *argv],
        env=nodes.env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    nodes.procs[f"play {len(nodes.procs)}"] = proc
    out, err = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def record(nodes, tmp_path, name, overrides=None):
    return nodes.start(
        "logger",
        "logger",
        # Longer than a DDS heartbeat (3 s), so that a sample a busy machine dropped
        # is resent before the logger gives up on it.
        {"output_path": str(tmp_path / name), "drain_timeout_s": 5.0, **(overrides or {})},
        stderr=subprocess.PIPE,
    )


def test_a_played_log_records_as_it_was(tmp_path, nodes, short_log):
    logger = record(nodes, tmp_path, "again.mcap")
    done = play(nodes, str(short_log), "--as-fast-as-possible", "--wait-for-subscribers", "30")
    assert done.returncode == 0, done.stderr
    assert logger.wait(timeout=60) == 0, logger.stderr.read().decode()[-2000:]
    original = messages(short_log)
    again = messages(tmp_path / "again.mcap", topics=set(original))
    assert again.keys() == original.keys()
    for topic, datas in original.items():
        assert again[topic] == datas, topic
    assert "played 3001 messages" in done.stdout
    assert "/stage/encoder 500" in done.stdout


def _catches(pid: int, signum: int) -> bool:
    """Whether the process has a handler for ``signum`` (SigCgt in /proc)."""
    with open(f"/proc/{pid}/status") as status:
        caught = next(line for line in status if line.startswith("SigCgt:"))
    return bool(int(caught.split()[1], 16) >> (signum - 1) & 1)


def _has_participant(pid: int) -> bool:
    """Whether the process maps a Fast DDS shared-memory segment (its participant is up)."""
    try:
        with open(f"/proc/{pid}/maps") as maps:
            return any("/dev/shm/fast" in line for line in maps)
    except OSError:
        return False


def test_a_play_that_seems_stuck_says_where_it_is_on_sigusr1(nodes, short_log):
    proc = subprocess.Popen(
        [sys.executable, "-m", "precision_stage_ros", "play", str(short_log), "--loop"],
        env=nodes.env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    nodes.procs["play"] = proc
    deadline = time.monotonic() + 60
    # Its handler is there from main's start; what this test is about is a play that
    # plays: wait until its DDS participant exists (a busy machine took over 1 s to
    # build the parser and init rclpy, and the Ctrl-C below came before the playing).
    while not (_catches(proc.pid, signal.SIGUSR1) and _has_participant(proc.pid)):
        assert time.monotonic() < deadline, "play never started"
        time.sleep(0.05)
    proc.send_signal(signal.SIGUSR1)
    time.sleep(1.0)
    assert proc.poll() is None  # it printed its stacks and went on
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "most recent call first" in err and "precision_stage_ros" in err, err
    assert "stopped by Ctrl-C after" in out, out


# The Fast DDS deadlock in a participant's deletion (ros.lifecycle.shutdown), stood in for.
STUCK_PLAY = """
import sys, time
from rclpy.node import Node
Node.destroy_node = lambda self: time.sleep(600)
from precision_stage_ros.app.cli import main
raise SystemExit(main(sys.argv[1:]))
"""


def test_a_play_whose_leaving_hangs_has_said_its_result_and_ends(nodes, short_log):
    done = subprocess.run(
        [sys.executable, "-c", STUCK_PLAY, "play", str(short_log), "--as-fast-as-possible"],
        env={**nodes.env, "PRECISION_STAGE_SHUTDOWN_GRACE_S": "2"},
        capture_output=True,
        text=True,
        timeout=120,  # not the 600 s the deletion would take
    )
    assert done.returncode == 0, done.stderr
    assert "played 3001 messages" in done.stdout  # said before it left
    assert "did not finish destroying this node within 2 s" in done.stderr


def test_topics_and_remap_do_what_they_say(tmp_path, nodes, short_log):
    # The logger runs in /bench; only the encoder and the end marker are played,
    # remapped into it.
    logger = nodes.start(
        "logger",
        "logger",
        {"output_path": str(tmp_path / "part.mcap"), "peer_timeout_s": 600.0},
        ros_args=("-r", "__ns:=/bench"),
        stderr=subprocess.PIPE,
    )
    done = play(
        nodes,
        str(short_log),
        "--as-fast-as-possible",
        "--topics",
        "/stage/encoder",
        "/stage/done",
        "--remap",
        "/stage/encoder:=/bench/stage/encoder",
        "--remap",
        "/stage/done:=/bench/stage/done",
        "--wait-for-subscribers",
        "30",
    )
    assert done.returncode == 0, done.stderr
    assert "/bench/stage/encoder 500" in done.stdout and "/stage/state" not in done.stdout
    logger.terminate()  # its other topics never come: stop it
    logger.wait(timeout=60)
    again = messages(tmp_path / "part.mcap")
    assert again["/bench/stage/encoder"] == messages(short_log)["/stage/encoder"]
    assert not again.get("/bench/stage/state") and not again.get("/stage/encoder")


def test_playing_onto_a_live_topic_warns_of_the_merge(nodes, short_log):
    # Issue 25: play onto a topic another node publishes merged the two streams in
    # silence. A stage waiting for its controller publishes /stage/state already.
    nodes.start(
        "stage", "stage", {"duration_s": 0.05, "peer_timeout_s": 600.0}, stderr=subprocess.PIPE
    )
    done = play(
        nodes,
        str(short_log),
        "--as-fast-as-possible",
        "--topics",
        "/stage/state",
        "--wait-for-subscribers",
        "2",  # none comes (the stage reads commands): 2 s for discovery, then it plays
    )
    assert done.returncode == 0, done.stderr
    # (at least the stage: a node of an earlier test may still be leaving the graph)
    assert "warning: /stage/state has " in done.stderr, done.stderr
    assert "other publisher(s) on the graph" in done.stderr
    nodes.procs["stage"].terminate()
    nodes.procs["stage"].wait(timeout=60)


def test_bad_input_is_one_line(nodes, short_log):
    for argv, needle in [
        (["--topics", "/nope"], "--topics: '/nope' is not a topic"),
        (["--rate", "0"], "--rate: value 0.0 must be between"),
        (["--start-offset", "9"], "past the end of the log"),
        (["--remap", "/stage/encoder"], "is not FROM:=TO"),
        # Issue 25, R4: an RCLError traceback (a JointState on /clock's Clock topic).
        (["--remap", "/stage/state:=/clock"], "would both be played on /clock"),
    ]:
        done = play(nodes, str(short_log), *argv)
        assert done.returncode == 2, (argv, done.stderr)
        assert done.stderr.startswith("error: ") and needle in done.stderr, done.stderr
        assert done.stderr.count("\n") == 1


def drive(nodes, log, *extra):
    return play(
        nodes, str(log), "--drive", "controller", "--json", "--settling-time", "0.01", *extra
    )


def test_driving_a_controller_with_the_logged_parameters_gives_the_logged_answers(nodes, short_log):
    controller = nodes.start(
        "controller", "controller", {"command_subscribers": 1}, stderr=subprocess.PIPE
    )
    done = drive(nodes, short_log)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    # The same law on the same samples: the same forces and estimates, to the bit.
    assert result["samples"] == 500
    assert result["max_command_difference_n"] == 0.0
    assert result["max_estimate_difference"] == 0.0
    assert result["new"] == result["logged"]
    assert controller.wait(timeout=60) == 0, controller.stderr.read().decode()[-2000:]


def test_driving_a_controller_with_other_gains_shows_the_difference(tmp_path, nodes, short_log):
    controller = nodes.start(
        "controller",
        "controller",
        {"command_subscribers": 1, "ks_n_s_per_m": 70.0},
        stderr=subprocess.PIPE,
    )
    done = drive(nodes, short_log, "--csv", str(tmp_path / "bench.csv"))
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["samples"] == 500 and result["max_command_difference_n"] > 1e-3
    rows = (tmp_path / "bench.csv").read_text().splitlines()
    assert len(rows) == 501 and rows[0].startswith("time_s,logged_force_n,new_force_n")
    assert controller.wait(timeout=60) == 0, controller.stderr.read().decode()[-2000:]


def test_driving_without_a_controller_is_one_line(nodes, short_log):
    done = drive(nodes, short_log, "--wait-for-subscribers", "2")
    assert done.returncode == 1 or done.returncode == 2, done.stderr
    assert done.stderr.startswith("error: no controller answered") and done.stderr.count("\n") == 1


def test_driving_a_controller_that_batches_its_telemetry_is_one_line(nodes, short_log):
    # Its estimates and status come N samples at a time (the lean profile), and
    # --drive compares them sample by sample: it says so, rather than time out.
    controller = nodes.start(
        "controller",
        "controller",
        {"command_subscribers": 1, "telemetry_batch_samples": 10},
        stderr=subprocess.PIPE,
    )
    done = drive(nodes, short_log)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1, done.stderr
    assert "telemetry_batch_samples > 1" in done.stderr
    assert "start it with -p telemetry_batch_samples:=1" in done.stderr
    controller.send_signal(signal.SIGINT)  # still waiting for its readers
    assert controller.wait(timeout=30) == 0, controller.stderr.read().decode()[-2000:]


def test_a_damaged_chunk_is_not_played_and_is_named(tmp_path, nodes):
    scenario = load_scenario(overrides={"stage": {"duration_s": 0.05}}).with_mode(
        ControlMode.ADAPTIVE
    )
    trace = simulate(scenario.stage, scenario.controller, record_estimates=True)
    path = tmp_path / "chunks.mcap"
    write_simulation_log(path, scenario, trace, chunk_size_bytes=8192)
    data = bytearray(path.read_bytes())
    chunks, at = [], 8
    while True:  # the top-level records: (offset, opcode, length)
        opcode, length = struct.unpack_from("<BQ", data, at)
        if opcode == 0x0F:  # DataEnd
            break
        if opcode == 0x06:  # Chunk
            chunks.append((at, length))
        at += 9 + length
    at, length = chunks[len(chunks) // 2]
    data[at + 9 + length - 50] ^= 0x01  # inside its compressed records
    path.write_bytes(bytes(data))
    done = play(nodes, str(path), "--as-fast-as-possible")
    assert done.returncode == 0, done.stderr
    played = int(done.stdout.split("played ")[1].split(" messages")[0])
    assert f"not played: chunk {len(chunks) // 2 + 1} of {len(chunks)}" in done.stderr
    assert "log time" in done.stderr and 0 < played < 3001


def test_driving_a_controller_from_a_ros_log(tmp_path, nodes):
    from precision_stage_ros.app.pipeline import run_pipeline
    from precision_stage_ros.params.config import default_params_file

    log = tmp_path / "ros.mcap"
    run_pipeline(
        params_file=default_params_file(),
        mode=ControlMode.ADAPTIVE,
        mcap_path=log,
        domain_id=nodes.lease.domain_id,
        overrides={"stage": {"duration_s": 0.05}},
    )
    controller = nodes.start(
        "controller", "controller", {"command_subscribers": 1}, stderr=subprocess.PIPE
    )
    done = drive(nodes, log)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["samples"] == 500 and result["max_command_difference_n"] == 0.0
    assert result["max_estimate_difference"] == 0.0
    assert controller.wait(timeout=60) == 0, controller.stderr.read().decode()[-2000:]

"""Wiring: the real node executables over DDS, checked through the MCAP they leave."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy")

from precision_stage_ros.analysis.figures import figures_of
from precision_stage_ros.analysis.report import analyze
from precision_stage_ros.app.pipeline import (
    COMMAND,
    ENCODER,
    ESTIMATES,
    STATE,
    STATUS,
    run_pipeline,
)
from precision_stage_ros.evaluate.simulation import simulate
from precision_stage_ros.io.mcap_log import read_log
from precision_stage_ros.params.config import default_params_file, load_scenario
from precision_stage_ros.params.modes import ControlMode
from precision_stage_ros.ros import shm

from ..conftest import describe, running_children
from .conftest import fastdds_shm_files

pytestmark = pytest.mark.ros  # starts ROS 2 node processes

SHORT_S = 0.05
PER_SAMPLE_TOPICS = ("/clock", ENCODER, STATE, COMMAND, ESTIMATES, STATUS)


@pytest.fixture
def no_leftovers():
    """Every run must end with no child process and no new Fast DDS file of its
    domain (another test run's, or another xdist worker's, are theirs)."""
    before = fastdds_shm_files()
    yield
    # multiprocessing's resource tracker (an earlier module's pool) lives on, by design.
    assert [describe(pid) for pid in running_children()] == []
    assert shm.stale_files(before, _domain()) == set()


def _domain() -> int:
    import os

    return int(os.environ["ROS_DOMAIN_ID"])


@pytest.mark.parametrize("mode", list(ControlMode), ids=str)
def test_short_run_matches_the_core_sample_for_sample(tmp_path, mode, no_leftovers):
    result = run_pipeline(
        params_file=default_params_file(),
        mode=mode,
        mcap_path=tmp_path / "run.mcap",
        domain_id=_domain(),
        overrides={"stage": {"duration_s": SHORT_S}},
    )
    scenario = load_scenario(overrides={"stage": {"duration_s": SHORT_S}})
    trace = simulate(scenario.stage, scenario.with_mode(mode).controller, record_estimates=True)
    n = scenario.stage.samples
    assert result.stage_summary["samples"] == n
    assert result.stage_summary["missed_samples"] == 0

    log = read_log(result.mcap)
    for topic in PER_SAMPLE_TOPICS:
        assert log.counts[topic] == n, topic
    assert log.counts["/stage/done"] == 1
    command = log.joint_states(COMMAND)
    encoder = log.joint_states(ENCODER)
    state = log.joint_states(STATE)
    estimates = log.joint_states(ESTIMATES)
    # One message per sample, stamped t_k, in order.
    expected_stamps = np.arange(n, dtype=np.int64) * 100_000
    for series in (command, encoder, state, estimates):
        assert np.array_equal(series.stamp_ns, expected_stamps)
    np.testing.assert_allclose(command.effort[:, 0], trace.force_n, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        encoder.position[:, 0], trace.measured_position_m, rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(state.position[:, 0], trace.true_position_m, rtol=0, atol=1e-12)
    np.testing.assert_allclose(state.effort[:, 0], trace.force_n, rtol=0, atol=1e-12)
    np.testing.assert_allclose(estimates.position, trace.estimates, rtol=0, atol=1e-12)
    assert estimates.names == scenario.controller.estimate_names


def test_full_benchmark_run_reproduces_the_reference(tmp_path, reference_data, no_leftovers):
    result = run_pipeline(
        params_file=default_params_file(),
        mode=ControlMode.ADAPTIVE,
        mcap_path=tmp_path / "adaptive.mcap",
        domain_id=_domain(),
    )
    log = read_log(result.mcap)
    for topic in PER_SAMPLE_TOPICS:
        assert log.counts[topic] == 20_000, topic
    logged = figures_of(analyze(result.mcap))
    for key in ("rms_error_um", "peak_error_um", "max_force_n"):
        assert round(getattr(logged.metrics, key), 3) == pytest.approx(
            reference_data["adaptive"][key], abs=1e-9
        )
    assert logged.final_estimates == pytest.approx(
        reference_data["final_adaptive_estimates"], rel=1e-6
    )
    assert result.stage_summary["realtime_factor"] > 0  # reported, not judged here

    # analyze reads the same figures from the ROS log, and replay finds no difference.
    from precision_stage_ros.analysis.logs import open_run
    from precision_stage_ros.analysis.replay import replay_controller

    analysed = analyze(result.mcap)
    assert (
        round(analysed.rms_error_um, 3),
        round(analysed.peak_error_um, 3),
        round(analysed.max_force_n, 3),
    ) == (
        reference_data["adaptive"]["rms_error_um"],
        reference_data["adaptive"]["peak_error_um"],
        reference_data["adaptive"]["max_force_n"],
    )
    replay = replay_controller(open_run(result.mcap))
    assert replay.max_command_difference_n == 0.0 and replay.max_estimate_difference == 0.0

    # /diagnostics is in the log (issue 27), as rosbags and mcap read it, and analyze
    # counts its reports by level; it is not in the figures above.
    assert log.counts.get("/diagnostics", 0) >= 1
    assert sum(analysed.diagnostics.values()) == log.counts["/diagnostics"]
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    with result.mcap.open("rb") as handle:
        keys = {
            kv.key
            for _s, _c, _m, m in make_reader(
                handle, decoder_factories=[DecoderFactory()]
            ).iter_decoded_messages(topics=["/diagnostics"])
            for status in m.status
            for kv in status.values
        }
    # The controller's excitation figure (issue 27), beside its timing.
    assert "excitation least eigenvalue (run)" in keys
    with result.mcap.open("rb") as handle:
        decoded = [
            m.status[0].level
            for _s, _c, _m, m in make_reader(
                handle, decoder_factories=[DecoderFactory()]
            ).iter_decoded_messages(topics=["/diagnostics"])
        ]
    with AnyReader([result.mcap]) as reader:
        wanted = [c for c in reader.connections if c.topic == "/diagnostics"]
        levels = [
            reader.deserialize(raw, c.msgtype).status[0].level
            for c, _t, raw in reader.messages(connections=wanted)
        ]
    assert len(decoded) == len(levels) == log.counts["/diagnostics"]


def test_rosbags_reads_every_topic(tmp_path, no_leftovers):
    rosbags = pytest.importorskip("rosbags.highlevel")
    result = run_pipeline(
        params_file=default_params_file(),
        mode=ControlMode.FIXED,
        mcap_path=tmp_path / "run.mcap",
        domain_id=_domain(),
        overrides={"stage": {"duration_s": 0.01}},
    )
    with rosbags.AnyReader([result.mcap]) as reader:
        counts: dict[str, int] = {}
        for connection, _t, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    for topic in PER_SAMPLE_TOPICS:
        assert counts[topic] == 100


def test_a_node_failing_at_start_stops_the_run_at_once(tmp_path, no_leftovers):
    from precision_stage_ros.errors import ConfigError

    target = tmp_path / "run.mcap"
    target.mkdir()  # the logger cannot create its file
    with pytest.raises(ConfigError, match="logger exited with code 2: cannot write log"):
        run_pipeline(
            params_file=default_params_file(),
            mode=ControlMode.FIXED,
            mcap_path=target,
            domain_id=_domain(),
            timeout_s=60.0,
        )


def test_nodes_in_a_namespace(tmp_path, nodes):
    """`-r __ns:=/axis1` with a params file keyed for that namespace: the nodes get
    its values, and analyze and replay read the namespaced log as any other."""
    from precision_stage_ros.analysis.replay import replay_controller

    log = tmp_path / "axis1.mcap"
    params = tmp_path / "axis1.yaml"
    params.write_text(
        "/axis1/stage:\n  ros__parameters: {duration_s: 0.3}\n"
        "/axis1/controller:\n  ros__parameters: {ks_n_s_per_m: 60.0}\n"
        f"/axis1/logger:\n  ros__parameters: {{output_path: '{log}'}}\n"
    )
    for node in ("logger", "controller", "stage"):
        nodes.start(node, node, params_file=params, ros_args=("-r", "__ns:=/axis1"))
    for name, proc in nodes.procs.items():
        assert proc.wait(timeout=120) == 0, name

    run = read_log(log)
    assert run.namespace == "/axis1"
    assert run.counts[ENCODER] == run.counts[STATUS] == 3000
    assert run.parameters("controller")["ks_n_s_per_m"] == 60.0
    scenario = load_scenario(params)
    trace = simulate(scenario.stage, scenario.controller)
    logged, core = figures_of(analyze(log)).metrics, trace.metrics(0.2)
    assert logged.samples == core.samples == 3000
    for key in ("rms_error_um", "peak_error_um", "max_force_n"):
        assert getattr(logged, key) == pytest.approx(getattr(core, key), rel=1e-12), key
    assert analyze(log).namespace == "/axis1"
    replay = replay_controller(run)
    assert replay.samples == 3000 and replay.max_command_difference_n == 0.0


def test_the_logger_never_replaces_a_recording(tmp_path, no_leftovers):
    import subprocess

    from precision_stage_ros.app.pipeline import node_command
    from precision_stage_ros.app.ros_env import loopback_env

    log = tmp_path / "run.mcap"
    log.write_bytes(b"yesterday's run")
    done = subprocess.run(
        node_command("logger", default_params_file(), {"output_path": str(log)}),
        env=loopback_env(_domain()),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert (
        f"error: log {str(log)!r} already exists; choose another output_path, or set "
        "overwrite to replace it" in done.stderr
    )
    assert "Traceback" not in done.stderr
    assert log.read_bytes() == b"yesterday's run"


def test_where_a_stuck_process_was_is_read_from_its_stack_dump():
    """What ``stop_all`` reports for a node it had to kill: the main thread's innermost
    frame, from the dump faulthandler writes on SIGUSR1 (as the nodes register it)."""
    import signal
    import subprocess
    import sys
    import textwrap
    import time

    from precision_stage_ros.app.pipeline import main_thread_line

    script = textwrap.dedent(
        """
        import faulthandler, signal, threading, time
        faulthandler.register(signal.SIGUSR1, all_threads=True)
        threading.Thread(target=time.sleep, args=(30,), daemon=True).start()
        def napping():
            print("ready", flush=True)
            time.sleep(30)
        napping()
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline() == "ready\n"
        proc.send_signal(signal.SIGUSR1)
        time.sleep(1.0)
    finally:
        proc.kill()
    err = proc.communicate()[1]
    line = main_thread_line(err.splitlines())
    assert line.startswith('File "<string>"') and line.endswith("in napping"), err
    assert main_thread_line(["no dump here"]) == ""


def test_the_default_placement_gives_the_controller_a_core_of_its_own():
    from precision_stage_ros.app.pipeline import describe_placement
    from precision_stage_ros.app.ros_env import STAGE_SPIN_US, placement

    # Two CPUs: the controller alone; the stage shares its CPU with the logger,
    # so it blocks (looking would keep the logger off that CPU).
    auto = placement("auto", {3, 1})
    assert auto == {
        "stage": {"cpu_affinity": [1]},
        "controller": {"cpu_affinity": [3]},
        "logger": {"cpu_affinity": [1]},
    }
    assert describe_placement(auto) == "stage on CPU 1, controller on CPU 3, logger on CPU 1"
    # Paced by the wall clock, the stage keeps time: a core of its own, looking.
    assert placement("auto", {3, 1}, paced=True) == {
        "stage": {"cpu_affinity": [1], "command_spin_us": STAGE_SPIN_US},
        "controller": {"cpu_affinity": [3]},
        "logger": {"cpu_affinity": [3]},
    }
    # Three or more: a CPU each, the first three, and the stage, alone, looks.
    assert (
        placement("auto", {3, 1, 7, 9})
        == placement("auto", {3, 1, 7}, paced=True)
        == {
            "stage": {"cpu_affinity": [1], "command_spin_us": STAGE_SPIN_US},
            "controller": {"cpu_affinity": [3]},
            "logger": {"cpu_affinity": [7]},
        }
    )
    assert placement("auto", {0}) == {}  # one CPU: nothing to choose
    assert placement("none", {0, 1}) == {}
    assert describe_placement({}) == "CPUs as started"


def test_a_placement_given_per_node_looks_only_on_a_cpu_of_its_own():
    from precision_stage_ros.app.pipeline import describe_placement
    from precision_stage_ros.app.ros_env import STAGE_SPIN_US, placement

    # The controller apart: the stage shares its CPU with the logger, so it blocks
    # (looking would keep the logger off that CPU).
    apart = placement("0/1/0", {0, 1})
    assert apart == {
        "stage": {"cpu_affinity": [0]},
        "controller": {"cpu_affinity": [1]},
        "logger": {"cpu_affinity": [0]},
    }
    assert describe_placement(apart) == "stage on CPU 0, controller on CPU 1, logger on CPU 0"
    # The lock-step pair together: the stage must not look on the controller's CPU.
    assert "command_spin_us" not in placement("1/1/0", {0, 1})["stage"]
    # auto, spelled out.
    assert placement("3/7/3", {3, 7}) == placement("auto", {7, 3})
    # A CPU of its own: it looks.
    assert placement("3/7/7", {3, 7})["stage"] == {
        "cpu_affinity": [3],
        "command_spin_us": STAGE_SPIN_US,
    }
    assert placement("2/0/1", {0, 1, 2})["stage"] == {
        "cpu_affinity": [2],
        "command_spin_us": STAGE_SPIN_US,
    }


def test_the_lean_profile_is_set_on_the_stage_and_the_controller():
    from precision_stage_ros.app.pipeline import describe_placement, with_telemetry_batch
    from precision_stage_ros.app.ros_env import placement

    assert with_telemetry_batch({}, 1) == {}
    lean = with_telemetry_batch(placement("none"), 25)
    assert lean == {
        "stage": {"telemetry_batch_samples": 25},
        "controller": {"telemetry_batch_samples": 25},
    }
    assert describe_placement(lean) == "CPUs as started; telemetry in batches of 25 samples"
    both = with_telemetry_batch(placement("2/0/1", {0, 1, 2}), 25)
    assert both["stage"] == {
        "cpu_affinity": [2],
        "command_spin_us": 1000.0,
        "telemetry_batch_samples": 25,
    }


def test_benchmark_nodes_get_the_loopback_profile_unless_one_is_set():
    from precision_stage_ros.app.ros_env import FASTDDS_PROFILES, fastdds_major, loopback_env

    # Jazzy's wheels carry Fast DDS 2, Kilted's Fast DDS 3 (that the file picked is the
    # one Fast DDS reads: test_the_loopback_profile_takes_effect, by its effect).
    major = fastdds_major()
    assert major in (2, 3)
    variable = {2: "FASTRTPS_DEFAULT_PROFILES_FILE", 3: "FASTDDS_DEFAULT_PROFILES_FILE"}[major]
    env = loopback_env(7, {}, fastdds_profile=True)
    assert env[variable] == str(FASTDDS_PROFILES[major])
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert variable not in loopback_env(7, {})
    for name in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        # The caller's own profile is theirs: kept, and not joined by ours.
        own = loopback_env(7, {name: "/etc/mine.xml"}, fastdds_profile=True)
        assert own[name] == "/etc/mine.xml"
        assert set(own) & {"FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"} == {
            name
        }


@pytest.mark.parametrize("major", [2, 3])
def test_the_loopback_profile_reaches_no_other_address(major):
    import xml.etree.ElementTree as ET

    from precision_stage_ros.app.ros_env import FASTDDS_PROFILES

    ns = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.parse(FASTDDS_PROFILES[major]).getroot()
    transports = {
        t.findtext("p:transport_id", namespaces=ns): t
        for t in root.iterfind("p:transport_descriptors/p:transport_descriptor", ns)
    }
    (participant,) = root.iterfind("p:participant", ns)
    assert participant.get("is_default_profile") == "true"
    rtps = participant.find("p:rtps", ns)
    assert rtps is not None
    # Only the transports declared here: none of Fast DDS's built-in ones (UDP on
    # every interface among them).
    assert rtps.findtext("p:useBuiltinTransports", namespaces=ns) == "false"
    used = [t.text for t in rtps.iterfind("p:userTransports/p:transport_id", ns)]
    assert sorted(used) == sorted(transports)
    kinds = {name: t.findtext("p:type", namespaces=ns) for name, t in transports.items()}
    assert sorted(kinds.values()) == ["SHM", "UDPv4"]
    (udp,) = (t for t in transports.values() if t.findtext("p:type", namespaces=ns) == "UDPv4")
    assert [a.text for a in udp.iterfind("p:interfaceWhiteList/p:address", ns)] == ["127.0.0.1"]
    # The writers' profile sets timing only: reliability, history and durability stay
    # what each node asks for (a lossless log depends on them).
    (writer,) = root.iterfind("p:data_writer", ns)
    assert writer.get("is_default_profile") == "true"
    assert [child.tag.split("}")[1] for child in writer] == ["times"]
    (times,) = writer
    spelling = {
        2: ["heartbeatPeriod", "nackSupressionDuration"],
        3: ["heartbeat_period", "nack_supression_duration"],
    }[major]
    assert [child.tag.split("}")[1] for child in times] == spelling


def test_the_loopback_profile_takes_effect(no_leftovers):
    # Fast DDS sizes a participant's shared-memory segment by the profile's
    # segment_size (4 MiB here, against 512 KiB by default), so the segment a
    # participant started with the profile maps says which one it read.
    import os
    import subprocess
    import sys

    from precision_stage_ros.app.ros_env import PROFILE_VARIABLES, loopback_env

    base = {k: v for k, v in os.environ.items() if k not in PROFILE_VARIABLES}
    script = (
        "import os, rclpy\n"
        "from precision_stage_ros.ros import shm\n"
        "rclpy.init()\n"
        "node = rclpy.create_node('profile_probe')\n"
        "node.create_publisher(__import__('std_msgs.msg').msg.UInt64, 'probe', 10)\n"
        "sizes = [os.path.getsize(shm.SHM / n) for n in shm.used_by('self')\n"
        # Fast DDS 2 (Jazzy) names its files fastrtps_, Fast DDS 3 (Kilted) fastdds_.
        "         if n.startswith(('fastrtps_', 'fastdds_')) and '_port' not in n\n"
        "         and not n.endswith('_el')]\n"
        "print(max(sizes, default=0))\n"
        "node.destroy_node()\n"
        "rclpy.shutdown()\n"
    )
    sizes = {}
    for profile in (False, True):
        done = subprocess.run(
            [sys.executable, "-c", script],
            env=loopback_env(_domain(), base, fastdds_profile=profile),
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 0, done.stderr[-2000:]
        sizes[profile] = int(done.stdout.split()[-1])
    assert 512 * 1024 <= sizes[False] < 1024 * 1024, sizes
    assert sizes[True] >= 4 * 1024 * 1024, sizes

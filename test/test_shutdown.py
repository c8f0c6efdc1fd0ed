"""SIGINT or SIGTERM mid-run: every node exits 0, the log is finished, no DDS files stay."""

from __future__ import annotations

import json
import os
import signal
import subprocess

import numpy as np

import pytest

pytest.importorskip("rclpy")

from precision_stage_ros.config import default_params_file  # noqa: E402
from precision_stage_ros.pipeline import loopback_env, node_command  # noqa: E402

from .ros_helpers import fastdds_shm_files  # noqa: E402


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_mid_run_shuts_down_cleanly(tmp_path, sig):
    from mcap.reader import make_reader

    before = fastdds_shm_files()
    env = loopback_env(int(os.environ["ROS_DOMAIN_ID"]))
    params = default_params_file()
    log = tmp_path / "run.mcap"
    procs = {
        "logger": subprocess.Popen(node_command("logger", params, {"output_path": str(log)}),
                                   env=env, stderr=subprocess.PIPE),
        "controller": subprocess.Popen(node_command("controller", params), env=env,
                                       stderr=subprocess.PIPE),
        "stage": subprocess.Popen(node_command("stage", params, {"duration_s": 5.0}), env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE),
    }
    try:
        first = json.loads(procs["stage"].stdout.readline())  # the run is under way
        assert first["progress"] > 0
        for proc in procs.values():
            proc.send_signal(sig)
        codes = {name: proc.wait(timeout=30) for name, proc in procs.items()}
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert codes == {"logger": 0, "controller": 0, "stage": 0}, {
        name: proc.stderr.read().decode()[-500:] for name, proc in procs.items()}
    with log.open("rb") as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()  # present only when the file was finished
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count > 0
    assert fastdds_shm_files() - before == set()


def test_sigkilled_logger_leaves_a_log_readable_to_its_last_chunk(tmp_path, capsys):
    from precision_stage_ros.cli import main
    from precision_stage_ros.mcap_log import read_log

    from .ros_helpers import SHM

    before = fastdds_shm_files()
    env = loopback_env(int(os.environ["ROS_DOMAIN_ID"]))
    params = default_params_file()
    log = tmp_path / "killed.mcap"
    procs = {
        "logger": subprocess.Popen(node_command("logger", params, {
            "output_path": str(log), "chunk_size_bytes": 32768}), env=env),
        "controller": subprocess.Popen(node_command("controller", params), env=env),
        "stage": subprocess.Popen(node_command("stage", params, {"duration_s": 5.0}), env=env,
                                  stdout=subprocess.PIPE),
    }
    try:
        json.loads(procs["stage"].stdout.readline())  # 10 % of the run is done
        procs["logger"].kill()
        procs["logger"].wait(timeout=10)
        for name in ("stage", "controller"):
            procs[name].send_signal(signal.SIGINT)
            assert procs[name].wait(timeout=30) == 0
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        # The killed logger could not remove its shared memory; we do.
        for name in fastdds_shm_files() - before:
            (SHM / name).unlink(missing_ok=True)

    run = read_log(log)
    assert not run.complete
    assert run.counts["/stage/encoder"] > 0
    assert main(["analyze", str(log)]) == 0
    out = capsys.readouterr().out
    assert "read by scanning, up to the last whole chunk" in out
    assert "measured error: RMS" in out


def test_killing_and_restarting_the_controller_keeps_the_stage_safe(tmp_path):
    from precision_stage_ros.mcap_log import read_log

    from .ros_helpers import SHM

    before = fastdds_shm_files()
    env = loopback_env(int(os.environ["ROS_DOMAIN_ID"]))
    params = default_params_file()
    log = tmp_path / "restart.mcap"
    quick = {"finish_timeout_s": 3.0}
    controller_args = {**quick}
    procs = {
        "logger": subprocess.Popen(node_command("logger", params, {
            "output_path": str(log), "drain_timeout_s": 1.0}), env=env),
        "controller": subprocess.Popen(node_command("controller", params, controller_args),
                                       env=env),
        "stage": subprocess.Popen(node_command("stage", params, {
            "duration_s": 2.0, "command_timeout_s": 0.02, **quick}), env=env,
            stdout=subprocess.PIPE),
    }
    restarted = None
    try:
        json.loads(procs["stage"].stdout.readline())  # 10 % done
        procs["controller"].kill()
        procs["controller"].wait(timeout=10)
        restarted = subprocess.Popen(node_command("controller", params, controller_args),
                                     env=env)
        lines = [json.loads(line) for line in procs["stage"].stdout]
        assert procs["stage"].wait(timeout=60) == 0
        assert restarted.wait(timeout=60) == 0
        assert procs["logger"].wait(timeout=60) == 0
    finally:
        for proc in [*procs.values(), restarted]:
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
        # The killed controller could not remove its shared memory; we do.
        for name in fastdds_shm_files() - before:
            (SHM / name).unlink(missing_ok=True)

    summary = lines[-1]["summary"]
    assert summary["samples"] == 20_000
    assert 0 < summary["missed_samples"] < 20_000
    run = read_log(log)
    # The log is complete: every sample of the stage, and every answer that was given.
    for topic in ("/clock", "/stage/encoder", "/stage/state"):
        assert run.counts[topic] == 20_000, topic
    answered = run.counts["/controller/command"]
    assert 20_000 - summary["missed_samples"] - 2 <= answered <= 20_000
    applied = run.joint_states("/stage/state").effort[:, 0]
    assert np.isfinite(applied).all()
    assert np.abs(applied).max() <= 25.0
    # While the controller was gone the stage applied 0 N; the restarted one
    # ramped its force in (resume_ramp_s) instead of stepping to it.
    assert (applied == 0.0).sum() >= summary["missed_samples"]
    status = run.joint_states("/controller/status")
    restart = int(np.flatnonzero(np.diff(status.column("sample_index")) > 1)[0]) + 1
    after = status.column("force_n")[restart:restart + 300]
    assert abs(after[0]) <= 0.5
    assert np.abs(np.diff(np.concatenate([[0.0], after]))).max() <= 1.0

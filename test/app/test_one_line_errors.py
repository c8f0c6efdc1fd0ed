"""Issue 11, point 5: every bad input and every unwritable output is one
``error:`` line and a non-zero exit, never a traceback or an exit 0 with
nothing written."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from precision_stage_ros.app.cli import main
from precision_stage_ros.params.schema import MAX_ARRAY_ELEMENTS, MAX_SAMPLES


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_a_params_file_that_is_not_utf8(capsys, tmp_path):
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes("stage:\n  ros__parameters: {mass_kg: 0.5} # m\xe4ss\n".encode("latin-1"))
    code, _, err = run(capsys, "simulate", "--params-file", str(bad))
    assert code == 2
    assert "is not UTF-8 text (byte 0xe4" in one_error_line(err)


@pytest.mark.parametrize(
    "text, needle",
    [
        ("stage:\n  ros__parameters: {duration_s: 1.0e9}\n", f"at most {MAX_SAMPLES} samples"),
        ("controller:\n  ros__parameters: {ripple_harmonics: 3000}\n", "ripple_harmonics"),
        (
            "stage:\n  ros__parameters:\n    noise_sin_amplitudes_m: ["
            + ", ".join(["1.0e-9"] * 100)
            + "]\n    noise_sin_frequencies_hz: ["
            + ", ".join(["10.0"] * 100)
            + "]\n",
            f"at most {MAX_ARRAY_ELEMENTS} are allowed",
        ),
    ],
)
def test_sizes_are_refused_up_front_with_the_limit(capsys, tmp_path, text, needle):
    params = tmp_path / "big.yaml"
    params.write_text(text)
    code, _, err = run(capsys, "simulate", "--params-file", str(params))
    assert code == 2
    assert needle in one_error_line(err)


def test_csv_on_a_full_disk(capsys):
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full on this system")
    code, _, err = run(capsys, "simulate", "--mode", "fixed", "--csv", "/dev/full")
    assert code == 2
    assert "writing CSV '/dev/full' failed: No space left on device" in one_error_line(err)


@pytest.fixture(scope="module")
def short_log(tmp_path_factory):
    log = tmp_path_factory.mktemp("plots") / "short.mcap"
    params = log.with_suffix(".yaml")
    params.write_text("stage:\n  ros__parameters: {duration_s: 0.3}\n")
    assert (
        main(["simulate", "--params-file", str(params), "--mode", "adaptive", "--mcap", str(log)])
        == 0
    )
    return log


@pytest.mark.parametrize(
    "name, needle",
    [
        ("figure", "has no extension to name its format"),
        ("figure.xyz", "format 'xyz' is not supported"),
    ],
)
def test_a_plot_name_that_names_no_format_is_refused(capsys, short_log, tmp_path, name, needle):
    pytest.importorskip("matplotlib")
    target = tmp_path / name
    code, out, err = run(capsys, "analyze", str(short_log), "--plot", str(target))
    assert code == 2 and out == ""  # refused before the analysis is printed
    assert needle in one_error_line(err)
    assert not target.exists() and not target.with_suffix(".png").exists()


def test_a_plot_that_cannot_be_written(capsys, short_log, tmp_path):
    pytest.importorskip("matplotlib")
    target = tmp_path / "taken.png"
    target.mkdir()  # a directory where the file should go
    code, _, err = run(capsys, "analyze", str(short_log), "--plot", str(target))
    assert code == 2
    assert f"cannot write plot {str(target)!r}" in err.splitlines()[-1]


def test_simulate_mcap_refuses_an_existing_file(capsys, short_log, tmp_path):
    target = tmp_path / "exists.mcap"
    target.write_bytes(b"keep me")
    code, _, err = run(capsys, "simulate", "--mode", "fixed", "--mcap", str(target))
    assert code == 2
    assert "already exists" in one_error_line(err) and "--overwrite" in err
    assert target.read_bytes() == b"keep me"
    code, _, err = run(capsys, "simulate", "--mode", "fixed", "--mcap", str(target), "--overwrite")
    assert code == 0 and target.read_bytes()[:8] == b"\x89MCAP0\r\n"


@pytest.mark.ros
@pytest.mark.parametrize(
    "ros_args, needle",
    [
        (["--params-file", "/nonexistent/params.yaml"], "does not exist"),
        (["-r"], "Couldn't parse trailing -r flag"),
        (["-p", "ripple_sin_n:=[]"], "ripple_sin_n: the value given has no type ROS can read"),
        (["-p", "duration_s:=1.0e9"], f"at most {MAX_SAMPLES} samples"),
        (["--params-file", "LATIN1"], "is not UTF-8 text"),
    ],
)
def test_node_start_up_errors_are_one_line(tmp_path, ros_args, needle):
    pytest.importorskip("rclpy")
    latin1 = tmp_path / "latin1.yaml"
    latin1.write_bytes("stage:\n  ros__parameters: {mass_kg: 0.5} # m\xe4ss\n".encode("latin-1"))
    ros_args = [str(latin1) if a == "LATIN1" else a for a in ros_args]
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    proc = subprocess.run(
        [sys.executable, "-m", "precision_stage_ros.ros.stage_node", "--ros-args", *ros_args],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert needle in one_error_line(proc.stderr)


@pytest.mark.ros
def test_benchmark_refuses_a_domain_id_that_is_not_one(capsys):
    pytest.importorskip("rclpy")
    code, _, err = run(capsys, "benchmark", "--mode", "fixed", "--domain-id", "400")
    assert code == 2
    assert "--domain-id: value 400 is not a ROS domain (0..232)" in one_error_line(err)


@pytest.mark.parametrize("batch", ["0", "1001"])
def test_benchmark_refuses_a_telemetry_batch_out_of_bounds(capsys, batch):
    code, _, err = run(capsys, "benchmark", "--mode", "fixed", "--telemetry-batch", batch)
    assert code == 2
    assert f"telemetry_batch_samples: value {batch} must be" in one_error_line(err)


@pytest.mark.parametrize(
    ("cpus", "needle"),
    [
        ("0/1", "--cpus: expected auto, none, or a CPU index per node as STAGE/CONTROLLER/"),
        ("fast", "got 'fast'"),
        ("0/1/-1", "got '0/1/-1'"),
        ("0/4096/0", "--cpus 0/4096/0: CPU 4096 is not available to this process"),
    ],
)
def test_benchmark_refuses_a_placement_it_cannot_make(capsys, cpus, needle):
    # Before any process starts (rclpy is not needed to say so).
    code, _, err = run(capsys, "benchmark", "--mode", "fixed", "--cpus", cpus)
    assert code == 2
    assert needle in one_error_line(err)


def test_a_run_that_diverges_is_one_line_naming_the_sample(capsys):
    # A 1 mg stage under the benchmark's gains: the state passes 1e308 within 0.01 s
    # and the encoder cannot quantise it (issue 25, R2: an OverflowError traceback).
    code, out, err = run(capsys, "simulate", "--mode", "adaptive", "--set", "stage.mass_kg=1e-6")
    assert code == 2 and out == ""
    line = one_error_line(err)
    assert "the simulated run diverged at sample " in line and "unstable" in line


@pytest.mark.parametrize(
    "setting, needle",
    [
        ("stage.disturbance_frequency_hz=9973", "it would be a 27 Hz sine"),
        ("controller.reference_frequencies_hz=[2.0,6000.0]", "it would be a 4000 Hz sine"),
    ],
)
def test_a_sine_above_nyquist_is_refused_not_aliased(capsys, setting, needle):
    code, _, err = run(capsys, "simulate", "--set", setting)
    assert code == 2
    line = one_error_line(err)
    assert "is not below the Nyquist frequency (5000 Hz" in line and needle in line


@pytest.mark.parametrize(
    "argv, option",
    [
        (["verify", "--set", "stage.mass_kg=0.5"], "--set"),  # was --settling-time
        (["simulate", "--settling", "0.3"], "--settling"),
        (["analyze", "--skip", "x.mcap"], "--skip"),
    ],
)
def test_an_abbreviated_option_is_refused_not_guessed(capsys, argv, option):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert f"unrecognized arguments: {option}" in err
    assert "Traceback" not in err

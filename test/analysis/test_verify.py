"""verify: the margins of one scenario with adaptation frozen and live. On a linear
loop the frozen-at-θ₀ case is the analytic model's; limits are enforced."""

from __future__ import annotations

import math

import pytest

from precision_stage_ros.analysis.verify import Limits, verify
from precision_stage_ros.analysis.verify_text import format_verify
from precision_stage_ros.errors import ConfigError
from precision_stage_ros.params.config import load_scenario

from .test_frf import CONTROLLER, LINEAR_STAGE


def linear_scenario():
    return load_scenario(overrides={"stage": LINEAR_STAGE, "controller": CONTROLLER})


def test_four_cases_and_the_frozen_one_is_the_fixed_loop():
    cases, plan = verify(linear_scenario())
    assert [c.name for c in cases] == [
        "frozen at θ₀",
        "frozen at θ̂",
        "adapting, Γ × 1",
        "adapting, Γ × 0.1",
    ]
    # θ₀ is the true plant here: the margins the frf test checks against the model
    # (73.1° at 64 Hz on the rigid stage), and no gain margin.
    frozen = cases[0].response.margins
    assert frozen.phase_margin_deg == pytest.approx(73.06, rel=0.05)
    assert frozen.gain_crossover_hz == pytest.approx(63.98, rel=0.05)
    assert math.isinf(frozen.gain_margin_db)
    assert all(c.verdict == "ok" for c in cases), format_verify(cases, Limits(), plan)
    # Measured at constant velocity, friction off: a linear loop, measured as one.
    assert cases[0].response.operating_point.kind == "constant velocity"
    assert cases[0].response.trusted.mean() > 0.8


def test_a_case_below_the_limits_fails_with_the_figure():
    cases, plan = verify(linear_scenario(), limits=Limits(min_phase_margin_deg=80.0))
    assert all(any("phase margin" in f and "< 80 deg" in f for f in c.failures) for c in cases)
    assert "FAIL: phase margin" in format_verify(cases, Limits(min_phase_margin_deg=80.0), plan)


def test_the_command_exits_1_below_the_limits_and_2_without_an_excitation(tmp_path, capsys):
    import json

    from precision_stage_ros.app.cli import main

    assert main(["verify", "--json", "--min-phase-margin-deg", "80"]) == 2  # the benchmark
    capsys.readouterr()
    assert main(["verify", "--reduced-gain-scale", "2"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "has none" in err  # the benchmark: no excitation
    spec = tmp_path / "linear.yaml"
    import yaml

    spec.write_text(
        yaml.safe_dump(
            {
                "stage": {"ros__parameters": LINEAR_STAGE},
                "controller": {"ros__parameters": CONTROLLER},
            }
        )
    )
    assert main(["verify", "--params-file", str(spec), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert [c["verdict"] for c in result["cases"]] == ["ok"] * 4
    assert main(["verify", "--params-file", str(spec), "--min-phase-margin-deg", "80"]) == 1
    assert "below the limits" in capsys.readouterr().err


def test_bad_input_is_refused():
    with pytest.raises(ConfigError, match="not in \\(0, 1\\)"):
        verify(linear_scenario(), reduced_gain_scale=1.5)
    with pytest.raises(ConfigError, match="the scenario has none"):
        verify(load_scenario())


def test_an_acceptance_file_sets_the_limits_and_a_bad_one_is_named(tmp_path):
    from pathlib import Path

    from precision_stage_ros.analysis.verify import read_limits

    good = tmp_path / "limits.yaml"
    good.write_text("min_phase_margin_deg: 80\nmax_sensitivity_peak_db: 3.5\n")
    limits = read_limits(good, Limits())
    assert limits == Limits(min_phase_margin_deg=80.0, max_sensitivity_peak_db=3.5)
    for text, needle in (
        ("max_gain: 3\n", "unknown limit 'max_gain'"),
        ("min_gain_margin_db: fast\n", "'fast' is not a number"),
        ("- 6\n", "is not a mapping"),
    ):
        bad = tmp_path / "bad.yaml"
        bad.write_text(text)
        with pytest.raises(ConfigError, match=needle):
            read_limits(bad, Limits())
    with pytest.raises(ConfigError, match="acceptance file"):
        read_limits(Path(tmp_path / "missing.yaml"), Limits())


def test_the_plot_has_every_case(tmp_path):
    from precision_stage_ros.analysis.render import plot_verify  # matplotlib: a test need

    plot_verify(tmp_path / "verify.png", verify(linear_scenario())[0])
    assert (tmp_path / "verify.png").stat().st_size > 10_000


def test_a_nan_limit_and_the_estimates_of_a_fixed_run_are_refused(tmp_path, capsys):
    # Issue 25: a NaN limit judged nothing (and passed); a fixed run's log gave its θ₀
    # as if adaptation had found them.
    from precision_stage_ros.app.cli import main

    assert main(["verify", "--min-gain-margin-db", "nan"]) == 2
    assert "--min-gain-margin-db: value nan must be a finite number" in capsys.readouterr().err
    log = tmp_path / "fixed.mcap"
    argv = ["simulate", "--mode", "fixed", "--set", "stage.duration_s=0.1", "--mcap", str(log)]
    assert main(argv) == 0
    capsys.readouterr()
    assert main(["verify", "--estimates-from", str(log)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "ran in fixed mode" in err and err.count("\n") == 1


def test_the_case_logs_are_not_replaced_without_overwrite(tmp_path, capsys):
    from pathlib import Path

    from precision_stage_ros.app.cli import main

    example = Path(__file__).resolve().parents[2] / "config" / "flexible_stage.yaml"
    (tmp_path / "frozen-theta0.mcap").write_bytes(b"keep")
    assert main(["verify", "--params-file", str(example), "--logs", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --logs:") and "--overwrite" in err
    assert (tmp_path / "frozen-theta0.mcap").read_bytes() == b"keep"

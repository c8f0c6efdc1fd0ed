"""Reference conditioning (issue 27): the reference's peaks against their closed
forms, its force budget against the worst plant the bounds allow, and every command
that runs one refuses it before the run (or warns, when told to)."""

from __future__ import annotations

import json
import math

import pytest

from precision_stage_ros.app.cli import main
from precision_stage_ros.errors import ConfigError
from precision_stage_ros.model.conditioning import check_reference, reference_figures
from precision_stage_ros.params.config import load_scenario


def scenario(**controller):
    return load_scenario(overrides={"stage": {"duration_s": 1.0}, "controller": controller})


def test_one_sines_peaks_are_its_closed_forms():
    # a sin(ωt) at 5 Hz, sampled at 10 kHz: cos peaks at t = 0, sin at t = 50 ms, both
    # sample instants, so the peaks are a ω, a ω², a ω³ to rounding.
    a, w = 1e-3, 2 * math.pi * 5.0
    f = reference_figures(
        *_parts(scenario(reference_amplitudes_m=[a, 0.0], reference_frequencies_hz=[5.0, 2.0]))
    )
    assert f.peak_velocity_m_per_s == pytest.approx(a * w, rel=1e-12)
    assert f.peak_acceleration_m_per_s2 == pytest.approx(a * w**2, rel=1e-12)
    assert f.peak_jerk_m_per_s3 == pytest.approx(a * w**3, rel=1e-12)
    assert f.max_position_m == pytest.approx(a, rel=1e-12)
    assert f.min_position_m == pytest.approx(-a, rel=1e-12)


def test_the_benchmarks_peaks_and_its_force_budget():
    # Both sines' cosines are 1 at t = 0: the velocity and jerk peaks are the sums.
    s = load_scenario()
    f = reference_figures(s.stage, s.controller)
    a, w = (4e-4, 1.5e-4), (2 * math.pi * 2.0, 2 * math.pi * 5.0)
    assert f.peak_velocity_m_per_s == pytest.approx(a[0] * w[0] + a[1] * w[1], rel=1e-12)
    assert f.peak_jerk_m_per_s3 == pytest.approx(a[0] * w[0] ** 3 + a[1] * w[1] ** 3, rel=1e-12)
    # The budget's constant terms: f_c,max = 1.5 N and the ripple's |(1, 1)| = √2 N.
    assert f.budget_terms_n["friction"] == 1.5
    assert f.budget_terms_n["ripple"] == pytest.approx(math.sqrt(2))
    t = f.force_budget_at_s
    qd = a[0] * math.sin(w[0] * t) + a[1] * math.sin(w[1] * t)
    vd = a[0] * w[0] * math.cos(w[0] * t) + a[1] * w[1] * math.cos(w[1] * t)
    ad = -a[0] * w[0] ** 2 * math.sin(w[0] * t) - a[1] * w[1] ** 2 * math.sin(w[1] * t)
    assert f.force_budget_n == pytest.approx(
        1.2 * abs(ad) + 50.0 * abs(vd) + 500.0 * abs(qd) + 1.5 + math.sqrt(2), rel=1e-12
    )
    assert 0 < f.force_margin < 1 and check_reference(s.stage, s.controller)[1] == []


def test_a_ramp_travels_its_velocity_times_the_run():
    f = reference_figures(
        *_parts(
            scenario(
                reference_amplitudes_m=[0.0, 0.0],
                reference_velocity_m_per_s=0.01,
                reference_ramp_start_m=-0.004,
            )
        )
    )
    assert f.peak_velocity_m_per_s == 0.01 and f.peak_acceleration_m_per_s2 == 0.0
    assert f.min_position_m == -0.004
    assert f.max_position_m == pytest.approx(-0.004 + 0.01 * (1.0 - 1e-4), rel=1e-12)


def _parts(s):
    return s.stage, s.controller


def test_an_infeasible_reference_is_refused_before_the_run_naming_the_term(capsys):
    # 5 mm at 20 Hz: the worst mass the bounds allow needs 1.2 · 5e-3 · (40π)² ≈ 95 N.
    big = [
        "--set",
        "controller.reference_amplitudes_m=[5e-3,0.0]",
        "--set",
        "controller.reference_frequencies_hz=[20.0,5.0]",
    ]
    assert main(["simulate", "--mode", "fixed", *big, "--set", "stage.duration_s=0.3"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert "above force_limit_n 25 N" in err and "the mass term dominates" in err
    assert (
        main(
            [
                "simulate",
                "--mode",
                "fixed",
                *big,
                "--set",
                "stage.duration_s=0.3",
                "--allow-infeasible-reference",
            ]
        )
        == 0
    )
    assert "warning: the reference needs up to" in capsys.readouterr().err


@pytest.mark.parametrize(
    "setting, needle",
    [
        ("controller.max_velocity_m_per_s=0.005", "above max_velocity_m_per_s 0.005"),
        ("controller.max_acceleration_m_per_s2=0.1", "above max_acceleration_m_per_s2 0.1"),
        ("controller.max_jerk_m_per_s3=1.0", "above max_jerk_m_per_s3 1"),
        ("controller.travel_max_m=3e-4", "above travel_max_m 0.0003"),
    ],
)
def test_each_limit_is_named_with_the_value(capsys, setting, needle):
    assert main(["simulate", "--set", setting, "--set", "stage.duration_s=0.3"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and needle in err, err


@pytest.mark.parametrize(
    "setting, needle",
    [
        ("controller.max_velocity_m_per_s=0", "must be > 0"),
        ("controller.max_jerk_m_per_s3=-1", "must be > 0"),
        ("controller.travel_min_m=0.001", "outside the travel"),
        ("controller.travel_max_m=-0.001", "outside the travel"),
        (
            "controller.travel_min_m=0.01 controller.travel_max_m=0.005",
            "must be below travel_max_m",
        ),
    ],
)
def test_bad_limits_are_one_error_line(capsys, setting, needle):
    sets = [w for item in setting.split() for w in ("--set", item)]
    assert main(["simulate", *sets]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and needle in err, err


def test_check_reports_the_same_figures(tmp_path, capsys):
    log = tmp_path / "run.mcap"
    assert (
        main(["simulate", "--mode", "fixed", "--set", "stage.duration_s=0.3", "--mcap", str(log)])
        == 0
    )
    spec = tmp_path / "spec.yaml"
    spec.write_text("limits:\n  rms_error_um: 100.0\n")
    capsys.readouterr()
    main(["check", str(log), "--spec", str(spec), "--json"])
    got = json.loads(capsys.readouterr().out)["reference"]
    s = load_scenario(overrides={"stage": {"duration_s": 0.3}})
    want = reference_figures(s.stage, s.controller)
    assert got["force_budget_n"] == want.force_budget_n
    assert got["peak_velocity_m_per_s"] == want.peak_velocity_m_per_s
    assert got["violations"] == []


def test_a_sweep_refuses_the_scenario_that_breaks_them(tmp_path, capsys):
    argv = [
        "sweep",
        "--out",
        str(tmp_path / "s"),
        "--no-plot",
        "--vary",
        "controller.reference_amplitudes_m[0]=4e-4,5e-2",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: the scenario controller.reference_amplitudes_m[0]=0.05")
    with pytest.raises(ConfigError):
        check_reference(*_parts(scenario(reference_amplitudes_m=[5e-2, 0.0])))

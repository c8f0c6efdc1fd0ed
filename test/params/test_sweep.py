"""Grids and distributions over the schema: the values they make, and what they refuse."""

from __future__ import annotations

import math

import numpy as np
import pytest

from precision_stage_ros.errors import ConfigError
from precision_stage_ros.params.config import load_scenario
from precision_stage_ros.params.sweep import (
    apply_point,
    grid_points,
    monte_carlo_points,
    parse_distribution,
    parse_target,
    parse_vary,
    set_arguments,
)

BASE = load_scenario()


def test_a_range_includes_both_ends():
    axis = parse_vary("stage.mass_kg=0.45:0.95:11", BASE)
    assert len(axis.values) == 11
    assert axis.values[0] == 0.45 and axis.values[-1] == 0.95
    assert np.allclose(np.diff(axis.values), 0.05)


def test_listed_values_are_coerced_as_the_schema_says():
    axis = parse_vary("controller.ks_n_s_per_m=30,55,80", BASE)
    assert axis.values == (30.0, 55.0, 80.0) and all(isinstance(v, float) for v in axis.values)
    axis = parse_vary("stage.encoder_location=motor,load", BASE)
    assert axis.values == ("motor", "load")


def test_an_array_element_and_the_grid_product():
    ripple = parse_vary("stage.ripple_sin_n[0]=0.1,0.3", BASE)
    ks = parse_vary("controller.ks_n_s_per_m=30,55,80", BASE)
    points = grid_points([ripple, ks])
    assert len(points) == 6 and points[0] == {
        "stage.ripple_sin_n[0]": 0.1,
        "controller.ks_n_s_per_m": 30.0,
    }
    targets = {ripple.target.label: ripple.target, ks.target.label: ks.target}
    scenario = apply_point(BASE, points[-1], targets)
    assert scenario.stage.ripple_sin_n[0] == 0.3 and scenario.controller.ks_n_s_per_m == 80.0
    assert scenario.stage.ripple_cos_n == BASE.stage.ripple_cos_n
    assert set_arguments(points[-1], BASE, targets) == [
        f"stage.ripple_sin_n=[0.3{''.join(', ' + repr(v) for v in BASE.stage.ripple_sin_n[1:])}]",
        "controller.ks_n_s_per_m=80.0",
    ]


@pytest.mark.parametrize(
    "item, needle",
    [
        ("stage.nope=1,2", "unknown parameter 'nope'"),
        ("mass_kg=1,2", "is not NODE.NAME"),
        ("stage.mass_kg=0.5:0.9:1", "a range of 1 point(s); it needs at least 2"),
        ("stage.mass_kg=0.5", "1 value(s); a sweep needs at least 2"),
        ("stage.mass_kg=-1,0.5", "must be > 0"),
        ("stage.ripple_sin_n=0.1,0.2", "is an array: name one element"),
        ("stage.ripple_sin_n[5]=0.1,0.2", "has 1 element(s)"),
        ("stage.mass_kg[0]=0.1,0.2", "takes no index"),
        ("stage.mass_kg=0.5,0.5", "all the same"),
        ("stage.mass_kg=0.5:0.9:2.5", "is not a whole number"),
        ("logger.log_dir=a,b", "is not NODE.NAME"),
    ],
)
def test_bad_axes_are_named(item, needle):
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(").replace(")", r"\)")):
        parse_vary(item, BASE)


def test_the_same_seed_makes_the_same_draws():
    dists = [
        parse_distribution("stage.mass_kg=normal(0.65,0.05)", BASE),
        parse_distribution("stage.coulomb_friction_n=uniform(0.3,0.8)", BASE),
        parse_distribution("controller.ks_n_s_per_m=choice(30,55)", BASE),
    ]
    a = monte_carlo_points(dists, 500, 7, BASE)
    assert a == monte_carlo_points(dists, 500, 7, BASE)
    assert a != monte_carlo_points(dists, 500, 8, BASE)
    mass = np.array([p["stage.mass_kg"] for p in a])
    friction = np.array([p["stage.coulomb_friction_n"] for p in a])
    assert abs(mass.mean() - 0.65) < 4 * 0.05 / math.sqrt(500)
    assert abs(mass.std() - 0.05) < 0.01
    assert friction.min() >= 0.3 and friction.max() <= 0.8
    assert {p["controller.ks_n_s_per_m"] for p in a} == {30.0, 55.0}


def test_a_normal_near_a_bound_is_truncated_to_the_range():
    # damping >= 0: normal(0.05, 0.025) has 2.3 % below 0 -> refused; normal(0.1,
    # 0.04) 0.6 % -> truncated: no draw below 0, and the draws are otherwise normal.
    with pytest.raises(ConfigError, match=r"puts 2.28 % of its draws outside .* refused"):
        parse_distribution("stage.damping_n_s_per_m=normal(0.05,0.025)", BASE)
    dist = parse_distribution("stage.damping_n_s_per_m=normal(0.1,0.04)", BASE)
    draws = [p["stage.damping_n_s_per_m"] for p in monte_carlo_points([dist], 3000, 1, BASE)]
    assert min(draws) >= 0.0 and abs(float(np.median(draws)) - 0.1) < 0.005


@pytest.mark.parametrize(
    "item, needle",
    [
        ("stage.mass_kg=normal(0.65,0.5)", "9.68 % of its draws outside the parameter's range"),
        ("stage.mass_kg=uniform(-0.1,0.5)", "must be > 0"),
        ("stage.mass_kg=uniform(0.5,0.4)", "needs low < high"),
        ("stage.mass_kg=normal(0.65)", "takes two finite numbers"),
        ("stage.mass_kg=normal(0.65,0)", "must be > 0"),
        ("stage.mass_kg=gamma(1,2)", "KIND one of normal"),
        ("stage.actuator_delay_samples=normal(2,1)", "use choice"),
        ("stage.mass_kg=choice(0.5)", "at least 2 values"),
        ("stage.mass_kg=lognormal(-0.4,0.1)", None),
        # Issue 25: accepted, with no effect, and the rows mislabelled.
        ("controller.mode=choice(fixed,adaptive)", "controller.mode cannot be varied"),
    ],
)
def test_bad_distributions_are_named(item, needle):
    if needle is None:  # a lognormal fits (0, inf): accepted
        assert parse_distribution(item, BASE).kind == "lognormal"
        return
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(")):
        parse_distribution(item, BASE)


def test_a_point_the_scenario_cannot_take_is_named():
    # A controller rate that is not the stage's: the two disagree on a shared parameter.
    axis = parse_vary("controller.sample_rate_hz=10000,5000", BASE)
    point = {axis.target.label: 5000.0}
    with pytest.raises(ConfigError, match="controller.sample_rate_hz=5000.0"):
        apply_point(BASE, point, {axis.target.label: axis.target})


def test_targets_name_their_label():
    assert parse_target("stage.ripple_cos_n[0]").label == "stage.ripple_cos_n[0]"

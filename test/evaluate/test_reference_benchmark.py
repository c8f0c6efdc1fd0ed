"""The core reproduces the reference benchmark (benchmark.md) exactly."""

from __future__ import annotations

import pytest

from precision_stage_ros.evaluate.simulation import simulate
from precision_stage_ros.params.modes import ControlMode


@pytest.fixture(scope="module")
def traces(benchmark_scenario):
    return {
        mode: simulate(benchmark_scenario.stage, benchmark_scenario.with_mode(mode).controller)
        for mode in ControlMode
    }


@pytest.mark.parametrize("mode", list(ControlMode), ids=str)
def test_reference_figures_to_three_decimals(traces, reference_data, mode):
    metrics = traces[mode].metrics()
    expected = reference_data[mode.value]
    assert metrics.samples == 20_000
    assert metrics.saturated_samples == 0
    for key in ("rms_error_um", "peak_error_um", "max_force_n"):
        assert round(getattr(metrics, key), 3) == pytest.approx(expected[key], abs=1e-9), key


def test_final_adaptive_estimate_to_1e_6_relative(traces, reference_data):
    final = traces[ControlMode.ADAPTIVE].final_estimates
    assert final == pytest.approx(reference_data["final_adaptive_estimates"], rel=1e-6)


def test_fixed_mode_keeps_nominal_estimates(traces, benchmark_scenario):
    assert (
        traces[ControlMode.FIXED].final_estimates == benchmark_scenario.controller.initial_estimates
    )


def test_bundled_file_equals_schema_defaults(benchmark_scenario):
    from precision_stage_ros.params.values import (
        controller_params_from_values,
        stage_params_from_values,
    )

    assert benchmark_scenario.stage == stage_params_from_values({})
    assert benchmark_scenario.controller == controller_params_from_values({})

"""Unit tests of the ROS-free core's pieces."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from precision_stage_ros.model.controller import AdaptiveController
from precision_stage_ros.model.encoder import Encoder
from precision_stage_ros.model.reference import MultisineReference
from precision_stage_ros.model.regressor import Regressor
from precision_stage_ros.model.velocity_filter import VelocityFilter
from precision_stage_ros.params.modes import ControlMode
from precision_stage_ros.params.values import controller_params_from_values, estimate_names


def quantize(position_m, resolution_m):
    """The encoder without noise, at t = 0."""
    return Encoder(resolution_m=resolution_m).measure(position_m, 0.0)


class TestQuantisation:
    def test_rounds_to_nearest_count(self):
        assert quantize(1.24e-8, 1e-8) == pytest.approx(1e-8)
        assert quantize(1.56e-8, 1e-8) == pytest.approx(2e-8)
        assert quantize(-3.7e-8, 1e-8) == pytest.approx(-4e-8)

    @pytest.mark.parametrize("counts", [0.5, 1.5, 2.5, -0.5, -1.5])
    def test_ties_go_to_even_like_numpy(self, counts):
        assert quantize(counts, 1.0) == np.round(counts)

    def test_matches_numpy_on_many_values(self):
        rng = np.random.default_rng(1)
        xs = rng.uniform(-1e-3, 1e-3, 2000)
        ours = np.array([quantize(x, 1e-8) for x in xs])
        assert np.array_equal(ours, np.round(xs / 1e-8) * 1e-8)

    def test_encoder_adds_deterministic_noise_before_quantising(self):
        enc = Encoder(
            resolution_m=1e-8,
            noise_sin_amplitudes_m=[4e-9],
            noise_sin_frequencies_hz=[997.0],
            noise_cos_amplitudes_m=[2e-9],
            noise_cos_frequencies_hz=[619.0],
        )
        t = 3.3e-4
        noise = 4e-9 * math.sin(2 * math.pi * 997 * t) + 2e-9 * math.cos(2 * math.pi * 619 * t)
        assert enc.noise_m(t) == pytest.approx(noise, rel=1e-15)
        expected = round((1.234567e-6 + enc.noise_m(t)) / 1e-8) * 1e-8
        assert enc.measure(1.234567e-6, t) == expected
        assert enc.measure(0.0, 0.0) == enc.measure(0.0, 0.0)  # no hidden state


class TestVelocityFilter:
    def test_converges_to_a_constant_velocity(self):
        dt = 1e-4
        filt = VelocityFilter(cutoff_hz=400.0, dt_s=dt)
        for k in range(1, 2000):
            v = filt.update(k * dt * 1e-3)  # 1 mm/s ramp
        assert v == pytest.approx(1e-3, rel=1e-9)

    def test_first_order_step_response(self):
        dt = 1e-4
        filt = VelocityFilter(cutoff_hz=400.0, dt_s=dt)
        alpha = math.exp(-2 * math.pi * 400 * dt)
        assert filt.update(0.0) == 0.0
        first = filt.update(1e-8)  # one count in one sample
        assert first == pytest.approx((1 - alpha) * 1e-8 / dt)
        second = filt.update(1e-8)
        assert second == pytest.approx(alpha * first)

    def test_first_sample_is_not_differenced_against_zero(self):
        # A controller started with the stage at 1 mm must not see 10 m/s.
        filt = VelocityFilter(cutoff_hz=400.0, dt_s=1e-4)
        assert filt.update(1e-3) == 0.0
        filt.reprime()
        assert filt.update(2e-3) == 0.0


class TestRegressor:
    def test_two_harmonics_have_eight_terms_in_order(self):
        reg = Regressor(
            ripple_harmonics=2, ripple_pitch_m=5e-3, friction_velocity_scale_m_per_s=2e-4
        )
        q, v = 1.1e-3, 3e-4
        y = reg.evaluate(0.7, -0.2, q, v)
        phase = 2 * math.pi * q / 5e-3
        assert y == pytest.approx(
            [
                0.7,
                -0.2,
                q,
                math.tanh(v / 2e-4),
                math.sin(phase),
                math.cos(phase),
                math.sin(2 * phase),
                math.cos(2 * phase),
            ],
            rel=1e-12,
        )

    def test_names_match_regressor_order(self):
        assert estimate_names(2) == (
            "mass_kg",
            "damping_n_s_per_m",
            "stiffness_n_per_m",
            "coulomb_friction_n",
            "ripple_sin_1_n",
            "ripple_cos_1_n",
            "ripple_sin_2_n",
            "ripple_cos_2_n",
        )


class TestReference:
    def test_derivatives_are_consistent(self):
        ref = MultisineReference(amplitudes_m=[4e-4, 1.5e-4, 2e-5], frequencies_hz=[2.0, 5.0, 11.0])
        t, h = 0.123, 1e-6
        q0, v0, a0 = ref.evaluate(t)
        assert (ref.evaluate(t + h)[0] - ref.evaluate(t - h)[0]) / (2 * h) == pytest.approx(
            v0, rel=1e-6
        )
        assert (ref.evaluate(t + h)[1] - ref.evaluate(t - h)[1]) / (2 * h) == pytest.approx(
            a0, rel=1e-6
        )


def _controller(**overrides):
    return AdaptiveController(controller_params_from_values(overrides))


def _drive(ctrl: AdaptiveController, positions) -> list:
    return [ctrl.step(k, q) for k, q in enumerate(positions)]


POSITIONS = [1e-6 * math.sin(0.01 * k) + 3e-7 * k / 100 for k in range(400)]


class TestAdaptation:
    @pytest.mark.parametrize("mode", list(ControlMode), ids=str)
    def test_force_within_limit(self, mode):
        ctrl = _controller(mode=mode.value, force_limit_n=0.5)
        outs = _drive(ctrl, [1e-3 * (k % 7) for k in range(300)])
        assert all(abs(o.force_n) <= 0.5 for o in outs)
        assert any(o.saturated for o in outs)

    def test_fixed_mode_never_adapts(self):
        ctrl = _controller(mode="fixed")
        th0 = list(ctrl.estimates)
        outs = _drive(ctrl, POSITIONS)
        assert ctrl.estimates == th0
        assert not any(o.adaptation_active for o in outs)

    def test_adaptive_mode_adapts(self):
        ctrl = _controller(mode="adaptive")
        th0 = list(ctrl.estimates)
        outs = _drive(ctrl, POSITIONS)
        assert ctrl.estimates != th0
        assert all(o.adaptation_active for o in outs)

    def test_projection_keeps_every_estimate_within_bounds(self):
        lower = [0.40, 9.0, 170.0, 0.15, -0.01, -0.01]
        upper = [0.50, 11.0, 190.0, 0.25, 0.01, 0.01]
        ctrl = _controller(lower_bounds=lower, upper_bounds=upper, adaptation_gains=[1e7] * 6)
        hit_lower = hit_upper = False
        for k in range(2000):
            q = 5e-4 * math.sin(0.003 * k) * (1 + (k % 13))
            ctrl.step(k, q)
            for th, lo, hi in zip(ctrl.estimates, lower, upper):
                assert lo <= th <= hi
                hit_lower |= th == lo
                hit_upper |= th == hi
        assert hit_lower and hit_upper  # the projection was actually exercised

    def test_saturation_gate_freezes_estimates(self):
        ctrl = _controller(force_limit_n=1e-3)
        _drive(ctrl, POSITIONS[:5])
        before = list(ctrl.estimates)
        out = ctrl.step(5, 1e-3)  # a 1 mm error saturates a 1 mN limit
        assert out.saturated and not out.adaptation_active
        assert abs(out.unsaturated_force_n) > 1e-3 and abs(out.force_n) == 1e-3
        assert ctrl.estimates == before

    def test_leakage_pulls_toward_nominal(self):
        params = controller_params_from_values({})
        ctrl = AdaptiveController(
            replace(params, adaptation_gains=(0.0,) * 6, reference_amplitudes_m=(0.0, 0.0))
        )
        th0 = np.array(params.initial_estimates)
        ctrl.estimates = list(th0 + np.array([0.1, 1.0, 10.0, 0.1, 0.1, 0.1]))
        distance = [np.linalg.norm(np.array(ctrl.estimates) - th0)]
        for k in range(100):
            ctrl.step(k, 0.0)
            distance.append(np.linalg.norm(np.array(ctrl.estimates) - th0))
        assert all(b < a for a, b in zip(distance, distance[1:]))
        # dθ̂/dt = -σ(θ̂-θ₀): the explicit Euler factor per sample is (1 - σ dt).
        assert distance[-1] / distance[0] == pytest.approx((1 - 0.05 * 1e-4) ** 100, rel=1e-9)

    def test_reset_returns_to_nominal(self):
        ctrl = _controller()
        _drive(ctrl, POSITIONS)
        ctrl.reset_estimates()
        assert ctrl.estimates == list(ctrl.params.initial_estimates)

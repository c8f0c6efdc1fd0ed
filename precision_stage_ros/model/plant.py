"""The simulated single-axis stage: :data:`.equations.PLANT`, integrated with
semi-implicit Euler (v first, then x with the new v)."""

from __future__ import annotations

from typing import NamedTuple

from ..params.values import StageParams
from . import codegen
from .equations import MATH, PLANT, plant_constants


class PlantState(NamedTuple):
    position_m: float
    velocity_m_per_s: float


def plant_sizes(params: StageParams) -> dict[str, int]:
    return {"ripple": min(len(params.ripple_sin_n), len(params.ripple_cos_n))}


def stage_plant_constants(params: StageParams) -> dict[str, object]:
    return plant_constants(
        mass_kg=params.mass_kg,
        damping_n_s_per_m=params.damping_n_s_per_m,
        stiffness_n_per_m=params.stiffness_n_per_m,
        coulomb_friction_n=params.coulomb_friction_n,
        friction_velocity_scale_m_per_s=params.friction_velocity_scale_m_per_s,
        ripple_pitch_m=params.ripple_pitch_m,
        ripple_sin_n=params.ripple_sin_n,
        ripple_cos_n=params.ripple_cos_n,
        disturbance_amplitude_n=params.disturbance_amplitude_n,
        disturbance_frequency_hz=params.disturbance_frequency_hz,
    )


class Plant:
    __slots__ = ("params", "position_m", "velocity_m_per_s", "_step")

    def __init__(self, params: StageParams):
        self.params = params
        self.position_m = params.initial_position_m
        self.velocity_m_per_s = params.initial_velocity_m_per_s
        self._step = codegen.function(
            "plant_step",
            ("x", "v", "u", "t", "dt"),
            [PLANT],
            "x, v",
            constants={**MATH, **stage_plant_constants(params)},
            sizes=plant_sizes(params),
        )

    @property
    def state(self) -> PlantState:
        return PlantState(self.position_m, self.velocity_m_per_s)

    def step(self, force_n: float, t_s: float, dt_s: float) -> None:
        """Apply ``force_n`` over [t, t + dt)."""
        self.position_m, self.velocity_m_per_s = self._step(
            self.position_m, self.velocity_m_per_s, force_n, t_s, dt_s
        )

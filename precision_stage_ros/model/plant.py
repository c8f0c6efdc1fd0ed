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
            constants={**MATH, **plant_constants(params)},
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

"""The simulated single-axis stage: :func:`.stage_equations.plant_blocks` (the actuator,
the forces, and the rigid body or the motor and load bodies of the flexible modes)."""

from __future__ import annotations

from typing import NamedTuple

from ..params.values import StageParams
from . import codegen
from .codegen import MATH
from .stage_equations import PLANT_STATE, plant_blocks, plant_constants


class PlantState(NamedTuple):
    position_m: float
    velocity_m_per_s: float


def plant_sizes(params: StageParams) -> dict[str, int]:
    """How often each repeated statement of the plant's blocks is written: a
    feature that is off (0) writes nothing, so the default plant is the reference's."""
    loads = len(params.mass_modes())
    return {
        "ripple": min(len(params.ripple_sin_n), len(params.ripple_cos_n)),
        "delayed": 1 if params.actuator_delay_samples else 0,
        "lagged": 1 if params.current_loop_bandwidth_hz > 0 else 0,
        "loads": loads,
        "body_states": 2 + 2 * loads if loads else 0,
    }


def plant_state_names(params: StageParams) -> tuple[str, ...]:
    """The plant's state beyond the motor body's x and v (the features that are on)."""
    sizes = plant_sizes(params)
    return (
        ("delay_line",) * sizes["delayed"]
        + ("lag_force",) * sizes["lagged"]
        + tuple(f"{name}_{b}" for b in range(sizes["loads"]) for name in ("x_load", "v_load"))
    )


def sensed_body(params: StageParams) -> dict[str, str]:
    """The renaming that makes the encoder (and the recorded true state) see the (first)
    load body instead of the motor's: empty for a rigid stage or a collocated encoder."""
    if params.mass_modes() and params.encoder_location == "load":
        return {"x": "x_load_0", "v": "v_load_0"}
    return {}


class Plant:
    """``position_m`` and ``velocity_m_per_s`` are those of the body the encoder sees;
    ``applied_force_n`` the force the last step applied (after the actuator)."""

    __slots__ = (
        "params",
        "position_m",
        "velocity_m_per_s",
        "applied_force_n",
        "_step",
        "_motor",
        "_extra",
        "_sensed",
    )

    def __init__(self, params: StageParams):
        self.params = params
        self.position_m = params.initial_position_m
        self.velocity_m_per_s = params.initial_velocity_m_per_s
        self.applied_force_n = 0.0
        extra = plant_state_names(params)
        sizes = plant_sizes(params)
        constants = {
            **MATH,
            **plant_constants(params),
            "x0": params.initial_position_m,
            "v0": params.initial_velocity_m_per_s,
        }
        self._step = codegen.function(
            "plant_step",
            ("x", "v", "u", "t", "dt", *extra),
            plant_blocks(params),
            ", ".join(("x", "v", *(("u", *extra) if extra else ()))),
            constants=constants,
            sizes=sizes,
        )
        self._motor = (self.position_m, self.velocity_m_per_s)
        self._extra: tuple[object, ...] = ()
        if extra:
            initial = codegen.function(
                "plant_initial",
                (),
                [PLANT_STATE],
                ", ".join(extra) + ",",
                constants=constants,
                sizes=sizes,
            )
            self._extra = tuple(initial())
        self._sensed = extra.index("x_load_0") if sensed_body(params) else -1

    @property
    def state(self) -> PlantState:
        return PlantState(self.position_m, self.velocity_m_per_s)

    def step(self, force_n: float, t_s: float, dt_s: float) -> None:
        """Apply ``force_n`` (the command) over [t, t + dt)."""
        if not self._extra:  # the reference's stage: nothing but x and v
            self.position_m, self.velocity_m_per_s = self._step(
                self.position_m, self.velocity_m_per_s, force_n, t_s, dt_s
            )
            self.applied_force_n = force_n
            return
        if dt_s != self.params.dt_s:
            raise ValueError(f"this plant is discretised for dt {self.params.dt_s}, not {dt_s}")
        x, v, applied, *extra = self._step(*self._motor, force_n, t_s, dt_s, *self._extra)
        self._motor, self._extra, self.applied_force_n = (x, v), tuple(extra), applied
        if self._sensed < 0:
            self.position_m, self.velocity_m_per_s = x, v
        else:
            self.position_m, self.velocity_m_per_s = extra[self._sensed], extra[self._sensed + 1]

    @property
    def bodies(self) -> tuple[float, ...]:
        """(x, v) of the motor body, then of the first load body (the motor's again when rigid)."""
        names = plant_state_names(self.params)
        motor = self._motor if self._extra else (self.position_m, self.velocity_m_per_s)
        if "x_load_0" not in names:
            return (*motor, *motor)
        i = names.index("x_load_0")
        return (*motor, *self._extra[i : i + 2])  # type: ignore[arg-type]

"""Value types for the stage and controller parameters.

They are frozen and keyword-only. Field names are the ROS parameter names
declared in :mod:`precision_stage_ros.schema`, so a checked parameter mapping
becomes a value with :func:`stage_params_from_values` /
:func:`controller_params_from_values`, which also run the cross-field checks
(array lengths, bounds ordering, θ₀ inside its bounds).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields

from ..errors import ConfigError
from .fields import ControllerFields, StageFields
from .modes import ControlMode
from .schema import (
    CONTROLLER_SCHEMA,
    MAX_SAMPLES,
    STAGE_SCHEMA,
    ParamValue,
    check_values,
)


@dataclass(frozen=True)
class FlexibleMode:
    """One load body on a spring and damper to the motor body (see ``flexible_modes``)."""

    frequency_hz: float
    """Its coupled (free-free) resonance, with every other body present."""
    damping_ratio: float
    mass_ratio: float
    """m_load / mass_kg."""


@dataclass(frozen=True, kw_only=True)
class StageParams(StageFields):
    """The simulated stage: plant, encoder, disturbance and run length (the fields
    are the schema's, in ``fields.py``)."""

    def __post_init__(self) -> None:
        _same_length("ripple_sin_n", self.ripple_sin_n, "ripple_cos_n", self.ripple_cos_n)
        _same_length(
            "noise_sin_amplitudes_m",
            self.noise_sin_amplitudes_m,
            "noise_sin_frequencies_hz",
            self.noise_sin_frequencies_hz,
        )
        _same_length(
            "noise_cos_amplitudes_m",
            self.noise_cos_amplitudes_m,
            "noise_cos_frequencies_hz",
            self.noise_cos_frequencies_hz,
        )
        samples = self.duration_s * self.sample_rate_hz
        if abs(samples - round(samples)) > 1e-6 * max(1.0, samples):
            raise ConfigError(
                f"duration_s: value {self.duration_s!r} is not a whole number of samples "
                f"at sample_rate_hz {self.sample_rate_hz!r}"
            )
        nyquist_hz = self.sample_rate_hz / 2.0
        for name in ("flexible_mode_frequency_hz", "current_loop_bandwidth_hz"):
            if getattr(self, name) >= nyquist_hz:
                raise ConfigError(
                    f"{name}: value {getattr(self, name)!r} is not below the Nyquist "
                    f"frequency ({nyquist_hz:g} Hz at sample_rate_hz {self.sample_rate_hz!r})"
                )
        # A sine sampled above Nyquist is another, slower sine: refused, not aliased.
        _below_nyquist(
            "disturbance_frequency_hz",
            [self.disturbance_amplitude_n],
            [self.disturbance_frequency_hz],
            self.sample_rate_hz,
        )
        # The sensor noise's sines are not: they model noise as sampled (the benchmark's
        # 997 and 619 Hz at a 1 kHz rate are a paced run's noise, aliased as noise is).
        if self.flexible_mode_mass_ratio >= 1.0:
            raise ConfigError(
                f"flexible_mode_mass_ratio: value {self.flexible_mode_mass_ratio!r} must "
                "be < 1 (the motor body keeps the rest of mass_kg)"
            )
        _check_flexible_modes(self.flexible_modes, self.mass_modes(), nyquist_hz)
        if samples > MAX_SAMPLES:
            raise ConfigError(
                f"duration_s: value {self.duration_s!r} is {samples:.4g} samples at "
                f"sample_rate_hz {self.sample_rate_hz!r}; at most {MAX_SAMPLES} samples "
                f"({MAX_SAMPLES / self.sample_rate_hz:g} s at this rate) are allowed"
            )

    @property
    def dt_s(self) -> float:
        return 1.0 / self.sample_rate_hz

    @property
    def samples(self) -> int:
        return int(round(self.duration_s * self.sample_rate_hz))

    @property
    def ripple_harmonics(self) -> int:
        return len(self.ripple_sin_n)

    def mass_modes(self) -> tuple[FlexibleMode, ...]:
        """Every flexible mode, in the order of the load bodies: flexible_mode_* first (if its
        frequency is above 0), then the triples of ``flexible_modes``."""
        first = (
            (
                FlexibleMode(
                    self.flexible_mode_frequency_hz,
                    self.flexible_mode_damping_ratio,
                    self.flexible_mode_mass_ratio,
                ),
            )
            if self.flexible_mode_frequency_hz > 0
            else ()
        )
        more = self.flexible_modes
        return first + tuple(
            FlexibleMode(*more[i : i + 3]) for i in range(0, len(more) - len(more) % 3, 3)
        )

    def true_estimates(self) -> tuple[float, ...]:
        """The plant's true values, in the controller's estimate order."""
        ripple: list[float] = []
        for sin_n, cos_n in zip(self.ripple_sin_n, self.ripple_cos_n):
            ripple += [sin_n, cos_n]
        return (
            self.mass_kg,
            self.damping_n_s_per_m,
            self.stiffness_n_per_m,
            self.coulomb_friction_n,
            *ripple,
        )


@dataclass(frozen=True, kw_only=True)
class ControllerParams(ControllerFields):
    """The adaptive controller's gains, bounds, model constants and reference (the
    fields are the schema's, in ``fields.py``)."""

    def __post_init__(self) -> None:
        if not isinstance(self.mode, ControlMode):
            object.__setattr__(self, "mode", parse_mode(self.mode))
        n = self.estimate_count
        for name in ("adaptation_gains", "initial_estimates", "lower_bounds", "upper_bounds"):
            value = getattr(self, name)
            if len(value) != n:
                raise ConfigError(
                    f"{name}: value {list(value)!r} has {len(value)} elements, expected "
                    f"{n} (4 + 2·ripple_harmonics with ripple_harmonics = "
                    f"{self.ripple_harmonics})"
                )
        names = estimate_names(self.ripple_harmonics)
        for i, (lo, hi, th0) in enumerate(
            zip(self.lower_bounds, self.upper_bounds, self.initial_estimates)
        ):
            if lo > hi:
                raise ConfigError(
                    f"lower_bounds: value {lo!r} for {names[i]} is above upper_bounds value {hi!r}"
                )
            if not lo <= th0 <= hi:
                raise ConfigError(
                    f"initial_estimates: value {th0!r} for {names[i]} is outside [{lo!r}, {hi!r}]"
                )
        if self.lower_bounds[0] <= 0.0:
            raise ConfigError(
                f"lower_bounds: value {self.lower_bounds[0]!r} for mass_kg must be > 0 "
                "(the projection must keep the mass estimate physical)"
            )
        _same_length(
            "reference_amplitudes_m",
            self.reference_amplitudes_m,
            "reference_frequencies_hz",
            self.reference_frequencies_hz,
        )
        _below_nyquist(
            "reference_frequencies_hz",
            self.reference_amplitudes_m,
            self.reference_frequencies_hz,
            self.sample_rate_hz,
        )
        if self.excitation != "none":
            nyquist_hz, grid_hz = self.sample_rate_hz / 2.0, self.excitation_grid_hz
            if not self.excitation_min_hz < self.excitation_max_hz < nyquist_hz:
                raise ConfigError(
                    f"excitation_max_hz: value {self.excitation_max_hz!r} must be above "
                    f"excitation_min_hz {self.excitation_min_hz!r} and below the Nyquist "
                    f"frequency {nyquist_hz:g} Hz"
                )
            if self.excitation_min_hz < grid_hz:
                raise ConfigError(
                    f"excitation_min_hz: value {self.excitation_min_hz!r} is below the grid "
                    f"of a period of {self.excitation_period_samples} samples ({grid_hz:g} Hz):"
                    " lengthen excitation_period_samples"
                )
            _below_nyquist_lines(self.excitation_extra_lines_hz, nyquist_hz)
        self._check_limits()

    def _check_limits(self) -> None:
        if not self.travel_min_m < self.travel_max_m:
            raise ConfigError(
                f"travel_min_m: value {self.travel_min_m!r} must be below travel_max_m "
                f"{self.travel_max_m!r}"
            )
        if abs(self.safe_force_n) > self.force_limit_n:
            raise ConfigError(
                f"safe_force_n: value {self.safe_force_n!r} exceeds "
                f"force_limit_n {self.force_limit_n!r}"
            )

    @property
    def dt_s(self) -> float:
        return 1.0 / self.sample_rate_hz

    @property
    def estimate_count(self) -> int:
        return 4 + 2 * self.ripple_harmonics

    @property
    def excitation_grid_hz(self) -> float:
        """The spacing of the excitation period's FFT grid."""
        return self.sample_rate_hz / self.excitation_period_samples

    @property
    def excitation_cycle_samples(self) -> int:
        """The samples after which d repeats: one period, or every realization's periods."""
        if self.excitation_realizations == 1:
            return self.excitation_period_samples
        return (
            self.excitation_period_samples
            * self.excitation_realizations
            * self.excitation_realization_periods
        )

    @property
    def estimate_names(self) -> tuple[str, ...]:
        return estimate_names(self.ripple_harmonics)


def _below_nyquist_lines(lines_hz: Sequence[float], nyquist_hz: float) -> None:
    if not all(math.isfinite(f) and f < nyquist_hz for f in lines_hz):
        raise ConfigError(
            f"excitation_extra_lines_hz: value {list(lines_hz)!r} holds lines that are not "
            f"finite or not below the Nyquist frequency {nyquist_hz:g} Hz"
        )


def estimate_names(ripple_harmonics: int) -> tuple[str, ...]:
    """Names of θ̂'s elements, in order: they label estimates in logs and JSON."""
    names = ["mass_kg", "damping_n_s_per_m", "stiffness_n_per_m", "coulomb_friction_n"]
    for j in range(1, ripple_harmonics + 1):
        names += [f"ripple_sin_{j}_n", f"ripple_cos_{j}_n"]
    return tuple(names)


def parse_mode(value: object) -> ControlMode:
    try:
        return ControlMode(value)
    except ValueError:
        raise ConfigError(
            f"mode: value {value!r} is not one of {', '.join(m.value for m in ControlMode)}"
        ) from None


def _below_nyquist(
    name: str, amplitudes: Sequence[float], frequencies_hz: Sequence[float], rate_hz: float
) -> None:
    """ConfigError for a component with an amplitude at or above the Nyquist frequency."""
    nyquist_hz = rate_hz / 2.0
    for amplitude, f_hz in zip(amplitudes, frequencies_hz):
        if amplitude != 0.0 and abs(f_hz) >= nyquist_hz:
            raise ConfigError(
                f"{name}: value {f_hz!r} is not below the Nyquist frequency ({nyquist_hz:g} Hz "
                f"at sample_rate_hz {rate_hz!r}); sampled, it would be a {_alias(f_hz, rate_hz):g}"
                " Hz sine"
            )


def _alias(f_hz: float, rate_hz: float) -> float:
    folded = abs(f_hz) % rate_hz
    return min(folded, rate_hz - folded)


def _check_flexible_modes(
    triples: tuple[float, ...], modes: tuple[FlexibleMode, ...], nyquist_hz: float
) -> None:
    name = "flexible_modes"
    if len(triples) % 3:
        raise ConfigError(
            f"{name}: value {list(triples)!r} has {len(triples)} elements, not a whole number "
            "of (frequency_hz, damping_ratio, mass_ratio) triples"
        )
    for mode in modes[len(modes) - len(triples) // 3 :]:
        if not (math.isfinite(mode.frequency_hz) and 0.0 < mode.frequency_hz < nyquist_hz):
            raise ConfigError(
                f"{name}: frequency {mode.frequency_hz!r} Hz is not in (0, {nyquist_hz:g}) Hz "
                "(above 0 and below the Nyquist frequency)"
            )
        if not (math.isfinite(mode.damping_ratio) and mode.damping_ratio >= 0.0):
            raise ConfigError(f"{name}: damping ratio {mode.damping_ratio!r} must be ≥ 0")
        if not (math.isfinite(mode.mass_ratio) and 0.0 < mode.mass_ratio < 1.0):
            raise ConfigError(f"{name}: mass ratio {mode.mass_ratio!r} must be in (0, 1)")
    frequencies = sorted(m.frequency_hz for m in modes)
    if any(b <= a for a, b in zip(frequencies, frequencies[1:])):
        raise ConfigError(
            f"{name}: the flexible modes' frequencies {frequencies!r} Hz are not distinct"
        )
    loads = sum(m.mass_ratio for m in modes)
    if len(modes) > 1 and loads >= 1.0:
        raise ConfigError(
            f"{name}: the load bodies' mass ratios sum to {loads!r}; they must sum below 1 "
            "(the motor body keeps the rest of mass_kg)"
        )


def _same_length(name_a: str, a: tuple[float, ...], name_b: str, b: tuple[float, ...]) -> None:
    if len(a) != len(b):
        raise ConfigError(
            f"{name_b}: value {list(b)!r} has {len(b)} elements but {name_a} has {len(a)}"
        )


def _core_values(values: Mapping[str, ParamValue], cls: type) -> dict[str, object]:
    return {f.name: values[f.name] for f in fields(cls)}


def stage_params_from_values(values: Mapping[str, object]) -> StageParams:
    """Build StageParams from (partial) parameter values, checking each one."""
    checked = check_values("stage", STAGE_SCHEMA, values)
    return StageParams(**_core_values(checked, StageParams))  # type: ignore[arg-type]


def controller_params_from_values(values: Mapping[str, object]) -> ControllerParams:
    """Build ControllerParams from (partial) parameter values, checking each one."""
    checked = check_values("controller", CONTROLLER_SCHEMA, values)
    return ControllerParams(**_core_values(checked, ControllerParams))  # type: ignore[arg-type]


def as_values(params: StageParams | ControllerParams) -> dict[str, ParamValue]:
    """The parameter mapping for a value (the inverse of ``*_from_values``)."""
    # Every field is immutable (numbers, strings, tuples, the mode), so a shallow
    # read is a copy; dataclasses.asdict deep-copies each tuple, and was most of a
    # sweep's planning (2.0 of 7.0 ms per scenario, measured 2026-12-21).
    out: dict[str, ParamValue] = {}
    for f in fields(params):
        value = getattr(params, f.name)
        out[f.name] = value.value if isinstance(value, ControlMode) else value
    return out


# Facts of the one physical set-up that the stage and the controller each hold:
# the loop's sample rate, the magnet pitch, the friction model's velocity scale.
# A run whose nodes disagree on one of them would run to the end with every
# sample rejected (the rate) or a model of another machine, so they must agree:
# offline (params files), and between running nodes (their parameter records).
SHARED_PARAMETERS = ("sample_rate_hz", "ripple_pitch_m", "friction_velocity_scale_m_per_s")


def disagreements(stage: Mapping[str, object], controller: Mapping[str, object]) -> list[str]:
    """One text per shared parameter whose values differ (empty when they agree)."""
    return [
        f"{name}: the controller has {controller[name]!r}, the stage {stage[name]!r}"
        for name in SHARED_PARAMETERS
        if name in stage and name in controller and stage[name] != controller[name]
    ]


def check_consistent(stage: StageParams, controller: ControllerParams) -> None:
    """The checks that need both nodes' parameters."""
    differ = disagreements(
        {name: getattr(stage, name) for name in SHARED_PARAMETERS},
        {name: getattr(controller, name) for name in SHARED_PARAMETERS},
    )
    if differ:
        raise ConfigError("stage and controller disagree: " + "; ".join(differ))
    if not controller.travel_min_m <= stage.initial_position_m <= controller.travel_max_m:
        raise ConfigError(
            f"initial_position_m: value {stage.initial_position_m!r} is outside the travel "
            f"[{controller.travel_min_m!r}, {controller.travel_max_m!r}] (travel_min_m, "
            "travel_max_m)"
        )
    period = controller.excitation_period_samples
    if controller.excitation != "none" and stage.samples % period:
        raise ConfigError(
            f"excitation_period_samples: value {period} does not divide the run's "
            f"{stage.samples} samples ({stage.samples / period:g} periods): a frequency "
            "response is measured over whole periods"
        )
    cycle = controller.excitation_cycle_samples
    if controller.excitation != "none" and stage.samples % cycle:
        raise ConfigError(
            f"excitation_realizations: {controller.excitation_realizations} realizations of "
            f"{controller.excitation_realization_periods} periods ({cycle} samples) do not "
            f"divide the run's {stage.samples} samples: every realization is measured whole"
        )

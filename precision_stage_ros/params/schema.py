"""The one declaration of every node parameter.

Each :class:`ParamSpec` gives a parameter's type, default, unit, range,
read-only flag and description. Everything else is generated from these
tables: the ROS ``ParameterDescriptor``s (``ros/parameters.py``), the value
checks used by the params-file loader and the on-set callbacks, and the
parameter tables in docs/parameters.md (``make generate``).

The defaults are the reference benchmark (``shared/reference/benchmark.md``);
``config/benchmark.yaml`` spells the same values out for ``--params-file``.

This module is ROS-free.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any

from ..errors import ConfigError

ParamValue = bool | int | float | str | tuple[int, ...] | tuple[float, ...] | tuple[str, ...]

# Sizes are refused up front, with the limit named, rather than found by the
# interpreter (MemoryError, RecursionError in the generated loop). Arrays hold
# per-term coefficients (ripple harmonics, noise terms, reference components):
# 64 is far beyond any physical model. 20 million samples is 2000 s at 10 kHz;
# `simulate --mcap` needs about 0.85 kB of memory per sample (measured: 843 MB
# for 1 million), so that is the most these 24 GiB machines hold.
MAX_ARRAY_ELEMENTS = 64
MAX_EXCITATION_LINES = 10_000
MAX_SAMPLES = 20_000_000


class ParamType(str, Enum):
    """The ROS parameter types this package uses."""

    BOOL = "bool"
    INTEGER = "integer"
    DOUBLE = "double"
    STRING = "string"
    INTEGER_ARRAY = "integer_array"
    DOUBLE_ARRAY = "double_array"
    STRING_ARRAY = "string_array"


@dataclass(frozen=True, kw_only=True)
class ParamSpec:
    """One parameter: what it is, what it may hold, and whether it may change."""

    name: str
    type: ParamType
    default: ParamValue
    unit: str
    description: str
    read_only: bool = False
    minimum: float | None = None
    maximum: float | None = None
    min_exclusive: bool = False
    choices: tuple[str, ...] = ()
    core: bool = True
    """True when the ROS-free core uses it: a field of the node's value type
    (StageParams, ControllerParams; see params/generate.py). False for node
    plumbing only."""
    value_type: str = ""
    """The value type's field type, when not the one ``type`` implies (an enum)."""
    max_elements: int = MAX_ARRAY_ELEMENTS
    """An array's longest (the excitation's lines are many more than a model's terms)."""
    unbounded: bool = False
    """An infinite value is allowed: a limit that is off (its default, ±inf)."""

    def coerce(self, value: object) -> ParamValue:
        """``value`` in this parameter's type (2 → 2.0 for a double), without the range
        checks; ConfigError if it cannot be."""
        return _coerce(self, value)

    def check(self, value: object) -> ParamValue:
        """Return ``value`` coerced to this parameter's type, or raise ConfigError."""
        coerced = _coerce(self, value)
        values: Sequence[object]
        if isinstance(coerced, tuple) and len(coerced) > self.max_elements:
            raise ConfigError(
                f"{self.name}: {len(coerced)} elements; at most {self.max_elements} are allowed"
            )
        if self.type in (ParamType.DOUBLE_ARRAY, ParamType.INTEGER_ARRAY):
            values = coerced  # type: ignore[assignment]
        elif self.type in (ParamType.DOUBLE, ParamType.INTEGER):
            values = (coerced,)
        else:
            values = ()
        for item in values:
            assert isinstance(item, (int, float))
            if math.isnan(item) or (math.isinf(item) and not self.unbounded):
                raise ConfigError(f"{self.name}: value {value!r} is not finite")
            if self.minimum is not None and (
                item < self.minimum or (self.min_exclusive and item == self.minimum)
            ):
                relation = ">" if self.min_exclusive else ">="
                raise ConfigError(
                    f"{self.name}: value {_show(value)} must be {relation} {self.minimum:g}"
                )
            if self.maximum is not None and item > self.maximum:
                raise ConfigError(f"{self.name}: value {_show(value)} must be <= {self.maximum:g}")
        if self.choices and coerced not in self.choices:
            raise ConfigError(
                f"{self.name}: value {value!r} is not one of {', '.join(self.choices)}"
            )
        return coerced


def _show(value: object) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(repr(v) for v in value) + "]"
    return repr(value)


def _is_integer(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


# Per array type: what an element may be, and what it becomes (2 -> 2.0 for doubles).
_ARRAY_ELEMENTS: dict[ParamType, tuple[Callable[[object], bool], Callable[[Any], object]]] = {
    ParamType.INTEGER_ARRAY: (_is_integer, int),
    ParamType.DOUBLE_ARRAY: (_is_number, float),
    ParamType.STRING_ARRAY: (lambda v: isinstance(v, str), str),
}


def _coerce(spec: ParamSpec, value: object) -> ParamValue:
    kind = spec.type
    if kind is ParamType.BOOL:
        if isinstance(value, bool):
            return value
    elif kind is ParamType.INTEGER:
        if _is_integer(value):
            return value  # type: ignore[return-value]
    elif kind is ParamType.DOUBLE:
        # ROS params files write 2 for 2.0; accept integers where a double is due.
        if _is_number(value):
            return float(value)  # type: ignore[arg-type]
    elif kind is ParamType.STRING:
        if isinstance(value, str):
            return value
    elif kind in _ARRAY_ELEMENTS:
        is_element, convert = _ARRAY_ELEMENTS[kind]
        if isinstance(value, (list, tuple)) and all(map(is_element, value)):
            return tuple(convert(v) for v in value)  # type: ignore[return-value]
    raise ConfigError(
        f"{spec.name}: value {_show(value)} has the wrong type, expected {kind.value}"
    )


def _d(name: str, default: float, unit: str, description: str, **kw: object) -> ParamSpec:
    return ParamSpec(
        name=name,
        type=ParamType.DOUBLE,
        default=float(default),
        unit=unit,
        description=description,
        **kw,  # type: ignore[arg-type]
    )


def _a(name: str, default: Sequence[float], unit: str, description: str, **kw: object) -> ParamSpec:
    return ParamSpec(
        name=name,
        type=ParamType.DOUBLE_ARRAY,
        default=tuple(float(v) for v in default),
        unit=unit,
        description=description,
        **kw,  # type: ignore[arg-type]
    )


# The same in all three nodes: where the node's threads run.
CPU_AFFINITY = ParamSpec(
    name="cpu_affinity",
    type=ParamType.INTEGER_ARRAY,
    # Not []: rclpy types an empty default as a byte array, so "as started" is [-1].
    default=(-1,),
    unit="CPU indices",
    description="The CPUs every thread of this node may run on (the node's own and "
    "Fast DDS's), set once its parameters are read; [-1] leaves them as the node was "
    "started (e.g. by taskset). `benchmark` sets it unless told --cpus none: on two "
    "cores the controller on one, the stage and the logger on the other (paced: the stage "
    "on one, the others on the other; measured: docs/performance.md, Process topology).",
    read_only=True,
    minimum=-1,
    core=False,
)

# The same in the stage and the controller: how their logger-only messages travel.
TELEMETRY_BATCH = ParamSpec(
    name="telemetry_batch_samples",
    type=ParamType.INTEGER,
    default=1,
    unit="samples",
    description="1 (default): every topic per sample. N > 1, the lean profile: the "
    "messages only the logger reads (/clock and stage/state from the stage, "
    "controller/estimates and controller/status from the controller) go N samples at "
    "a time on stage/telemetry and controller/telemetry, and the logger writes each to "
    "its own topic, so the log is the same. Live, only stage/encoder and "
    "controller/command are then per sample (docs/nodes.md, Topics).",
    read_only=True,
    minimum=1,
    maximum=1000,
    core=False,
)

# The same in the stage and the controller: the execution time of every sample.
RECORD_TIMING = ParamSpec(
    name="record_timing",
    type=ParamType.BOOL,
    default=True,
    unit="",
    description="Publish each sample's execution time on stage/timing (round trip, "
    "integration) or controller/timing (compute, DDS write), which the logger records and "
    "analyze reports (median, p99, p99.9, max, share over the sample period). False: "
    "neither timed nor published (to measure what recording it costs).",
    read_only=True,
    core=False,
)

# The same in the stage and the controller: each waits for its readers at start.
SUBSCRIBER_TIMEOUT = _d(
    "subscriber_timeout_s",
    60.0,
    "s",
    "How long to wait for subscribers before giving up (exit code 1).",
    read_only=True,
    minimum=0.0,
    core=False,
)
# The same in all three nodes: how long a peer may be gone mid-run.
PEER_TIMEOUT = _d(
    "peer_timeout_s",
    5.0,
    "s (wall clock)",
    "Mid-run, how long a peer may be "
    "silent or gone before this node ends the run and leaves with exit code 1: "
    "the controller and the logger when no encoder sample has come, the stage "
    "when no command has come or the logger has left the graph; the logger "
    "then marks the log as cut short. The controller also leaves when a stage "
    "it saw leaves the graph before the first sample. Keep it above the stage's "
    "command_timeout_s.",
    read_only=True,
    minimum=0.0,
    min_exclusive=True,
    core=False,
)

# --- the stage (plant, encoder, disturbance, run length) ---------------------

STAGE_SCHEMA: tuple[ParamSpec, ...] = (
    _d(
        "sample_rate_hz",
        10_000.0,
        "Hz",
        "Closed-loop sample rate (simulated time).",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
    ),
    _d(
        "duration_s",
        2.0,
        "s",
        "Length of the run in simulated time.",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
    ),
    _d(
        "mass_kg",
        0.65,
        "kg",
        "True moving mass m.",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
    ),
    _d("damping_n_s_per_m", 18.0, "N·s/m", "True viscous damping b.", read_only=True, minimum=0.0),
    _d("stiffness_n_per_m", 250.0, "N/m", "True stiffness k.", read_only=True),
    _d(
        "coulomb_friction_n",
        0.55,
        "N",
        "True smooth Coulomb friction f_c.",
        read_only=True,
        minimum=0.0,
    ),
    _d(
        "friction_velocity_scale_m_per_s",
        2.0e-4,
        "m/s",
        "Velocity scale v_s of the friction's tanh(v/v_s).",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
    ),
    _d(
        "ripple_pitch_m",
        5.0e-3,
        "m",
        "Spatial pitch p of the force ripple.",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
    ),
    _a(
        "ripple_sin_n",
        (0.32,),
        "N",
        "True ripple sine coefficients, one per harmonic j: a_s,j sin(2πjx/p).",
        read_only=True,
    ),
    _a(
        "ripple_cos_n",
        (-0.20,),
        "N",
        "True ripple cosine coefficients, one per harmonic j: a_c,j cos(2πjx/p).",
        read_only=True,
    ),
    _d(
        "disturbance_amplitude_n",
        0.04,
        "N",
        "Amplitude of the external disturbance d(t).",
        read_only=True,
    ),
    _d(
        "disturbance_frequency_hz",
        73.0,
        "Hz",
        "Frequency of the external disturbance.",
        read_only=True,
        minimum=0.0,
    ),
    _d(
        "encoder_resolution_m",
        1.0e-8,
        "m",
        "Encoder quantisation step.",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
    ),
    _a(
        "noise_sin_amplitudes_m",
        (4.0e-9,),
        "m",
        "Deterministic sensor noise: amplitudes of its sine terms.",
        read_only=True,
    ),
    _a(
        "noise_sin_frequencies_hz",
        (997.0,),
        "Hz",
        "Deterministic sensor noise: frequencies of its sine terms.",
        read_only=True,
    ),
    _a(
        "noise_cos_amplitudes_m",
        (2.0e-9,),
        "m",
        "Deterministic sensor noise: amplitudes of its cosine terms.",
        read_only=True,
    ),
    _a(
        "noise_cos_frequencies_hz",
        (619.0,),
        "Hz",
        "Deterministic sensor noise: frequencies of its cosine terms.",
        read_only=True,
    ),
    _d("initial_position_m", 0.0, "m", "True position at t = 0.", read_only=True),
    _d("initial_velocity_m_per_s", 0.0, "m/s", "True velocity at t = 0.", read_only=True),
    # What a real stage adds to the rigid body with an ideal actuator (all off by
    # default: the benchmark is the reference's rigid stage). docs/architecture.md,
    # "The plant beyond the rigid body".
    ParamSpec(
        name="actuator_delay_samples",
        type=ParamType.INTEGER,
        default=0,
        unit="samples",
        description="Computation and transport delay: the plant receives the command "
        "of sample k − n at sample k (0 N before the first n). 0: none.",
        read_only=True,
        minimum=0,
        maximum=1000,
    ),
    _d(
        "current_loop_bandwidth_hz",
        0.0,
        "Hz",
        "The current loop as a first-order lag of this −3 dB bandwidth between the "
        "(delayed) command and the force: f_k = β f_(k−1) + (1 − β) u_k, "
        "β = exp(−2π f_cl dt). 0: an ideal actuator. Below the Nyquist frequency.",
        read_only=True,
        minimum=0.0,
    ),
    _d(
        "flexible_mode_frequency_hz",
        0.0,
        "Hz",
        "One unmodelled flexible mode: a load body coupled to the motor body by a "
        "spring and a damper. The value is the coupled (free-free) resonance of the two "
        "bodies, f_r = √(k_s/μ)/2π with μ = m_motor·m_load/mass_kg. 0: a rigid stage. "
        "Below the Nyquist frequency.",
        read_only=True,
        minimum=0.0,
    ),
    _d(
        "flexible_mode_damping_ratio",
        0.02,
        "",
        "ζ of the flexible mode: c_s = 2ζμ(2πf_r).",
        read_only=True,
        minimum=0.0,
    ),
    _d(
        "flexible_mode_mass_ratio",
        0.2,
        "",
        "The load's share of mass_kg, m_load/mass_kg, in (0, 1); the motor body has "
        "the rest, the force, friction, ripple, damping and stiffness.",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
        maximum=1.0,
    ),
    _a(
        "flexible_modes",
        (),
        "",
        "More flexible modes, as (frequency_hz, damping_ratio, mass_ratio) triples, "
        "[f₂, ζ₂, r₂, f₃, ζ₃, r₃, …]: each one more load body on its own spring and damper "
        "to the motor body, r its share of mass_kg. The frequencies are the coupled "
        "(free-free) resonances of all the bodies together, with flexible_mode_frequency_hz's "
        "if that is on; the springs are solved to give them exactly. Distinct, below the "
        "Nyquist frequency, and the loads' mass ratios sum below 1. [] adds none.",
        read_only=True,
    ),
    ParamSpec(
        name="encoder_location",
        type=ParamType.STRING,
        default="motor",
        unit="",
        description="Which body the encoder (and stage/state) sees with a flexible "
        "mode: `motor` (collocated) or `load` (non-collocated).",
        choices=("motor", "load"),
        read_only=True,
    ),
    # Node plumbing (the lock-step protocol), not used by the ROS-free core.
    ParamSpec(
        name="pacing",
        type=ParamType.STRING,
        default="lockstep",
        unit="",
        description="`lockstep` (default, deterministic): each sample waits for its "
        "command. `realtime`: sample k is released at wall time t₀ + k·dt (t₀ when the "
        "run starts); over each sample the stage applies the newest command that has "
        "arrived by the end of its period, so a late command takes effect from the sample "
        "in which it arrived, and a sample with none new follows late_command_policy. "
        "stage/timing records per sample which command was applied and how late the "
        "sample was released; deadline misses are counted.",
        choices=("lockstep", "realtime"),
        read_only=True,
        core=False,
    ),
    ParamSpec(
        name="late_command_policy",
        type=ParamType.STRING,
        default="hold",
        unit="",
        description="pacing: realtime, a sample in whose period no new command arrived: "
        "`hold` applies the last command again, `zero` applies 0 N.",
        choices=("hold", "zero"),
        read_only=True,
        core=False,
    ),
    ParamSpec(
        name="wait_for_subscribers",
        type=ParamType.BOOL,
        default=True,
        unit="",
        description="Start only when the controller and logger are subscribed, so "
        "that no sample is lost.",
        read_only=True,
        core=False,
    ),
    ParamSpec(
        name="encoder_subscribers",
        type=ParamType.INTEGER,
        default=2,
        unit="",
        description="Subscribers stage/encoder must have before the run starts "
        "(controller + logger).",
        read_only=True,
        minimum=0,
        core=False,
    ),
    ParamSpec(
        name="state_subscribers",
        type=ParamType.INTEGER,
        default=1,
        unit="",
        description="Subscribers stage/state and /clock must have before the run starts (logger).",
        read_only=True,
        minimum=0,
        core=False,
    ),
    SUBSCRIBER_TIMEOUT,
    PEER_TIMEOUT,
    CPU_AFFINITY,
    TELEMETRY_BATCH,
    RECORD_TIMING,
    _d(
        "finish_timeout_s",
        15.0,
        "s (wall clock)",
        "At the end, how long to wait for the controller and logger to leave before "
        "leaving anyway, counted from the logger's last progress report.",
        read_only=True,
        minimum=0.0,
        core=False,
    ),
    _d(
        "command_timeout_s",
        1.0,
        "s (wall clock)",
        "Wait for the command of each sample; "
        "past it the stage applies 0 N and counts a missed sample.",
        minimum=0.0,
        min_exclusive=True,
        core=False,
    ),
    _d(
        "command_spin_us",
        0.0,
        "µs (wall clock)",
        "After sending a sample, look for its command this long, yielding the CPU "
        "between looks, before blocking on it. A blocked thread that is woken on a "
        "halted CPU costs tens of µs (more on a virtual machine); looking keeps the "
        "stage's CPU awake for the answer. Only for a stage with a CPU of its own: "
        "`benchmark` sets 1000 when it places the stage so (measured: docs/"
        "performance.md, Process topology). 0: block at once.",
        read_only=True,
        minimum=0.0,
        maximum=1_000_000.0,
        core=False,
    ),
    ParamSpec(
        name="max_logger_lag_samples",
        type=ParamType.INTEGER,
        default=10_000,
        unit="samples",
        description="Back-pressure: when the logger has recorded this "
        "many samples fewer than were sent, the stage holds (announcing it on "
        "stage/paused) until it is back within half of it; the data topics keep 20 000, "
        "so nothing is lost. 0: never hold.",
        read_only=True,
        minimum=0,
        core=False,
    ),
)

# --- the controller ------------------------------------------------------------

CONTROLLER_SCHEMA: tuple[ParamSpec, ...] = (
    ParamSpec(
        name="mode",
        type=ParamType.STRING,
        default="adaptive",
        unit="",
        description="`adaptive` (Slotine–Li update) or `fixed` (θ̂ = θ₀ always).",
        choices=("adaptive", "fixed"),
        value_type="ControlMode",
    ),
    _d(
        "sample_rate_hz",
        10_000.0,
        "Hz",
        "Sample rate the controller assumes; must equal the stage's.",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
    ),
    ParamSpec(
        name="ripple_harmonics",
        type=ParamType.INTEGER,
        default=1,
        unit="",
        description="Number N_h of ripple harmonics in the regressor (4 + 2·N_h terms).",
        read_only=True,
        minimum=0,
        maximum=(MAX_ARRAY_ELEMENTS - 4) // 2,
    ),
    _d("lambda_per_s", 300.0, "1/s", "Filtered-error bandwidth λ in s = ė + λe.", minimum=0.0),
    _d("ks_n_s_per_m", 55.0, "N·s/m", "Damping feedback gain k_s on s.", minimum=0.0),
    _a(
        "adaptation_gains",
        (2.0e2, 5.0e3, 5.0e2, 2.0e3, 4.0e2, 4.0e2),
        "per estimate",
        "Diagonal of Γ, one per estimate (4 + 2·N_h).",
        minimum=0.0,
    ),
    _d(
        "adaptation_gain_scale",
        1.0,
        "",
        'Γ is adaptation_gains times this: the commissioning step "enable adaptation at '
        'low gain" (e.g. 0.1), then raise it, live. 0 freezes θ̂ (with leakage still on).',
        minimum=0.0,
    ),
    _d("leakage_sigma_per_s", 0.05, "1/s", "σ-leakage pulling θ̂ toward θ₀.", minimum=0.0),
    _d(
        "adaptation_dead_zone_m_per_s",
        0.0,
        "m/s",
        "Dead zone on the filtered error: no update of θ̂ (leakage included) while |s| is "
        "at or below this, where the encoder's noise and quantisation, not model error, "
        "drive s (the lesson's robustification, beside leakage). 0: off.",
        minimum=0.0,
    ),
    _d(
        "force_limit_n",
        25.0,
        "N",
        "Actuator force limit; adaptation freezes beyond it.",
        minimum=0.0,
        min_exclusive=True,
    ),
    _d(
        "velocity_filter_cutoff_hz",
        400.0,
        "Hz",
        "Cut-off of the first-order low-pass on the differentiated encoder.",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
    ),
    _d(
        "friction_velocity_scale_m_per_s",
        2.0e-4,
        "m/s",
        "Velocity scale v_s of the friction regressor tanh(v̂/v_s).",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
    ),
    _d(
        "ripple_pitch_m",
        5.0e-3,
        "m",
        "Ripple pitch p used by the regressor.",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
    ),
    _a(
        "initial_estimates",
        (0.45, 10.0, 180.0, 0.20, 0.0, 0.0),
        "SI per estimate",
        "θ₀: initial and nominal estimates [m, b, k, f_c, a_s,1, a_c,1, ...].",
    ),
    _a(
        "lower_bounds",
        (0.20, 0.0, 50.0, 0.0, -1.0, -1.0),
        "SI per estimate",
        "Projection lower bounds on θ̂.",
    ),
    _a(
        "upper_bounds",
        (1.20, 50.0, 500.0, 1.5, 1.0, 1.0),
        "SI per estimate",
        "Projection upper bounds on θ̂.",
    ),
    _d(
        "slew_rate_limit_n_per_s",
        1.0e6,
        "N/s",
        "Largest rate of change of u between "
        "samples (on top of the force limit); adaptation freezes while it binds.",
        minimum=0.0,
        min_exclusive=True,
    ),
    _d(
        "max_position_jump_m",
        1.0e-3,
        "m",
        "Plausibility bound: an encoder sample further "
        "than this from the previous one is rejected as a fault.",
        minimum=0.0,
        min_exclusive=True,
    ),
    _d(
        "safe_force_n",
        0.0,
        "N",
        "Force held while a sample is rejected or a fault is "
        "latched; |safe_force_n| must not exceed force_limit_n.",
    ),
    _d(
        "resume_ramp_s",
        0.01,
        "s",
        "Soft start: a controller that starts mid-run, or "
        "resumes after a fault reset, ramps its force in over this time (adaptation frozen).",
        minimum=0.0,
    ),
    ParamSpec(
        name="fault_latch_count",
        type=ParamType.INTEGER,
        default=10,
        unit="samples",
        description="Consecutive faults that latch the fault state (safe force until "
        "controller/reset_fault).",
        minimum=1,
    ),
    # The excitation for frequency-response measurement (issue 9): off by default.
    ParamSpec(
        name="excitation",
        type=ParamType.STRING,
        default="none",
        unit="",
        description="A force d added at the plant input, u = u_c + d, after the law (the "
        "slew limit and θ̂'s update see u_c): `none`, or `multisine`, a periodic sum of "
        "sines on log-spaced lines of the period's FFT grid. Recorded per sample "
        "(controller/status `excitation_n`).",
        choices=("none", "multisine"),
        read_only=True,
    ),
    _d(
        "excitation_amplitude_n",
        0.1,
        "N",
        "The multisine's peak |d| over a period.",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
    ),
    _d(
        "excitation_min_hz",
        10.0,
        "Hz",
        "The lowest line, in (0, Nyquist); at least the grid's spacing "
        "sample_rate_hz / excitation_period_samples.",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
    ),
    _d(
        "excitation_max_hz",
        1000.0,
        "Hz",
        "The highest line, above excitation_min_hz and below Nyquist.",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
    ),
    ParamSpec(
        name="excitation_lines",
        type=ParamType.INTEGER,
        default=30,
        unit="",
        description="Log-spaced lines over the band, each moved to the nearest bin of the "
        "period's FFT grid (lines that fall on one bin count once).",
        read_only=True,
        minimum=1,
        maximum=MAX_EXCITATION_LINES,
    ),
    ParamSpec(
        name="excitation_period_samples",
        type=ParamType.INTEGER,
        default=10_000,
        unit="samples",
        description="One period of the multisine (its grid: sample_rate_hz / this); a run "
        "with an excitation must last a whole number of periods.",
        read_only=True,
        minimum=4,
        maximum=10_000_000,
    ),
    ParamSpec(
        name="excitation_crest_optimised",
        type=ParamType.BOOL,
        default=True,
        unit="",
        description="Lower the multisine's crest factor (peak/RMS), and so give each line "
        "more power for the same peak force: from the random phases, 100 rounds of "
        "clipping the period at 1.4 times its RMS and keeping only the lines' phases "
        "(measured: 2.9-4.0 down to 2.3-2.6 for 25 log-spaced lines). "
        "false: the random phases as drawn.",
        read_only=True,
    ),
    ParamSpec(
        name="excitation_seed",
        type=ParamType.INTEGER,
        default=1,
        unit="",
        description="The seed of the lines' random phases (uniform in [0, 2π)).",
        read_only=True,
        minimum=0,
    ),
    _a(
        "excitation_extra_lines_hz",
        (0.0,),
        "Hz",
        "Lines added to the log-spaced ones, each moved to the nearest bin: dense lines "
        "where the loop is sharp (a mode, a crossover, a peak of |S|; verify places them "
        "from the model). Entries <= 0 are none (the default [0.0]: rclpy types an empty "
        "default as a byte array).",
        read_only=True,
        max_elements=MAX_EXCITATION_LINES,
    ),
    ParamSpec(
        name="excitation_realizations",
        type=ParamType.INTEGER,
        default=1,
        unit="",
        description="Random-phase realizations of the multisine, one after another, each "
        "for excitation_realization_periods periods (realization r draws its phases from "
        "excitation_seed + r): the spread of the response between realizations is the "
        "nonlinear distortion, the spread between a realization's periods the noise "
        "(Pintelon & Schoukens' robust method). 1: every period the same.",
        read_only=True,
        minimum=1,
        maximum=1000,
    ),
    ParamSpec(
        name="excitation_realization_periods",
        type=ParamType.INTEGER,
        default=3,
        unit="periods",
        description="How many periods each realization lasts, its first the transient "
        "after the phases change (so at least 3: one transient and two steady periods, "
        "the least a noise estimate needs). Only with excitation_realizations > 1.",
        read_only=True,
        minimum=3,
        maximum=1000,
    ),
    _a(
        "reference_amplitudes_m",
        (4.0e-4, 1.5e-4),
        "m",
        "Multisine reference: amplitude of each sine component.",
    ),
    _a(
        "reference_frequencies_hz",
        (2.0, 5.0),
        "Hz",
        "Multisine reference: frequency of each sine component.",
        read_only=True,
        minimum=0.0,
    ),
    _d(
        "reference_velocity_m_per_s",
        0.0,
        "m/s",
        "A constant-velocity ramp added to the reference, q_d = v t + Σ A_i sin(ω_i t): "
        "measured at constant velocity, friction is a constant force and the loop is "
        "linear (verify's default operating point). 0: none.",
        read_only=True,
    ),
    # Reference conditioning (issue 27): limits the reference is checked against before
    # a run, off (infinite) by default.
    _d(
        "max_velocity_m_per_s",
        math.inf,
        "m/s",
        "The reference's peak |q̇_d| may not exceed this (inf: no limit).",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
        unbounded=True,
    ),
    _d(
        "max_acceleration_m_per_s2",
        math.inf,
        "m/s²",
        "The reference's peak |q̈_d| may not exceed this (inf: no limit).",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
        unbounded=True,
    ),
    _d(
        "max_jerk_m_per_s3",
        math.inf,
        "m/s³",
        "The reference's peak |q⃛_d| may not exceed this (inf: no limit).",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
        unbounded=True,
    ),
    _d(
        "travel_min_m",
        -math.inf,
        "m",
        "The reference, and the stage's initial position, may not go below this (-inf: no limit).",
        read_only=True,
        unbounded=True,
    ),
    _d(
        "travel_max_m",
        math.inf,
        "m",
        "The reference, and the stage's initial position, may not go above this (inf: no limit).",
        read_only=True,
        unbounded=True,
    ),
    _d(
        "reference_ramp_start_m",
        0.0,
        "m",
        "Where the ramp starts: q_d = q_0 + v t + Σ A_i sin(ω_i t) (verify centres the ramp "
        "on the travel). Only with a ramp (reference_velocity_m_per_s ≠ 0).",
        read_only=True,
    ),
    # Node plumbing, not used by the ROS-free core.
    ParamSpec(
        name="wait_for_subscribers",
        type=ParamType.BOOL,
        default=True,
        unit="",
        description="Subscribe to the encoder only once the command and telemetry "
        "topics have their subscribers, so that no answer is lost.",
        read_only=True,
        core=False,
    ),
    ParamSpec(
        name="command_subscribers",
        type=ParamType.INTEGER,
        default=2,
        unit="",
        description="Subscribers controller/command must have first (stage + logger).",
        read_only=True,
        minimum=0,
        core=False,
    ),
    ParamSpec(
        name="telemetry_subscribers",
        type=ParamType.INTEGER,
        default=1,
        unit="",
        description="Subscribers controller/estimates and controller/status must have "
        "first (logger).",
        read_only=True,
        minimum=0,
        core=False,
    ),
    SUBSCRIBER_TIMEOUT,
    PEER_TIMEOUT,
    CPU_AFFINITY,
    TELEMETRY_BATCH,
    RECORD_TIMING,
    _d(
        "finish_timeout_s",
        15.0,
        "s (wall clock)",
        "At the end, how long to wait for every answer to be acknowledged, and then for "
        "the logger to leave, before leaving anyway.",
        read_only=True,
        minimum=0.0,
        core=False,
    ),
    _d(
        "encoder_timeout_s",
        1.0,
        "s (wall clock)",
        "Watchdog: once samples flow, a gap this long latches a fault.",
        minimum=0.0,
        min_exclusive=True,
        core=False,
    ),
    _d(
        "encoder_spin_us",
        0.0,
        "µs (wall clock)",
        "After answering a sample, look for the next encoder sample this long, yielding "
        "the CPU between looks, before blocking on it (the stage's command_spin_us, on "
        "this side). Only for a controller with a CPU of its own; `benchmark` leaves it "
        "at 0, since on 2 cores it shortened the round trip's median but not the run "
        "(measured: docs/performance.md, Process topology). 0: block at once.",
        read_only=True,
        minimum=0.0,
        maximum=1_000_000.0,
        core=False,
    ),
)

# --- the logger ----------------------------------------------------------------

LOGGER_SCHEMA: tuple[ParamSpec, ...] = (
    ParamSpec(
        name="output_path",
        type=ParamType.STRING,
        default="run.mcap",
        unit="",
        description="The MCAP file to write; its directory must exist.",
        read_only=True,
        core=False,
    ),
    ParamSpec(
        name="overwrite",
        type=ParamType.BOOL,
        default=False,
        unit="",
        description="Replace an existing file at output_path; otherwise the logger "
        "refuses to start, so that a recording is never lost to the next one.",
        read_only=True,
        core=False,
    ),
    ParamSpec(
        name="compression",
        type=ParamType.STRING,
        default="zstd",
        unit="",
        description="Chunk compression.",
        read_only=True,
        choices=("zstd", "lz4", "none"),
        core=False,
    ),
    ParamSpec(
        name="chunk_size_bytes",
        type=ParamType.INTEGER,
        default=1_048_576,
        unit="bytes",
        description="Target size of an MCAP chunk.",
        read_only=True,
        minimum=1024,
        core=False,
    ),
    _d(
        "drain_timeout_s",
        10.0,
        "s",
        "After the stage's end-of-run marker, how long to wait for the remaining messages "
        "once none has come.",
        read_only=True,
        minimum=0.0,
        core=False,
    ),
    PEER_TIMEOUT,
    CPU_AFFINITY,
    # The live view (io/live_view.py): served from the logger, which already takes
    # every message of the run, so that watching adds no reader to the loop's topics.
    ParamSpec(
        name="viewer",
        type=ParamType.BOOL,
        default=False,
        unit="",
        description="Serve the run live to the Foxglove app over its WebSocket protocol "
        "(foxglove-sdk, the `viewer` extra): every recorded topic, decimated for "
        "display, /clock as the server's time, and the parameters of "
        "viewer_parameter_node in the app's Parameters panel. The log still holds "
        "every sample.",
        read_only=True,
        core=False,
    ),
    ParamSpec(
        name="viewer_address",
        type=ParamType.STRING,
        default="127.0.0.1",
        unit="",
        description="The address the live view binds to; one that is not a loopback "
        "address needs viewer_allow_remote.",
        read_only=True,
        core=False,
    ),
    ParamSpec(
        name="viewer_port",
        type=ParamType.INTEGER,
        default=8765,
        unit="TCP port",
        description="The live view's port (8765: the app's default); 0 takes a free one, "
        "named in the logger's start-up line.",
        read_only=True,
        minimum=0,
        maximum=65535,
        core=False,
    ),
    ParamSpec(
        name="viewer_allow_remote",
        type=ParamType.BOOL,
        default=False,
        unit="",
        description="Let viewer_address be an address other machines can reach (the "
        "server has no authentication: anyone who reaches it can set parameters).",
        read_only=True,
        core=False,
    ),
    _d(
        "viewer_rate_hz",
        200.0,
        "Hz (simulated time)",
        "The live view's rate per per-sample topic: the first message of each "
        "1/viewer_rate_hz of simulated time is sent, the same sample on every topic.",
        read_only=True,
        minimum=0.0,
        min_exclusive=True,
        core=False,
    ),
    ParamSpec(
        name="viewer_parameter_node",
        type=ParamType.STRING,
        default="controller",
        unit="",
        description="The node whose parameters the live view offers (through that "
        "node's own parameter services, as `ros2 param set`); relative names are in "
        'the logger\'s namespace, "" offers none.',
        read_only=True,
        core=False,
    ),
)

SCHEMAS: Mapping[str, tuple[ParamSpec, ...]] = {
    "stage": STAGE_SCHEMA,
    "controller": CONTROLLER_SCHEMA,
    "logger": LOGGER_SCHEMA,
}


# Parameters rclpy declares on every node; params files and logs carry them too.
ROS_BUILTIN_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})


def without_builtins(values: Mapping[str, object]) -> dict[str, object]:
    return {name: v for name, v in values.items() if name not in ROS_BUILTIN_PARAMETERS}


def spec_by_name(schema: Sequence[ParamSpec]) -> dict[str, ParamSpec]:
    """Index a schema by parameter name."""
    return {spec.name: spec for spec in schema}


def defaults(schema: Sequence[ParamSpec]) -> dict[str, ParamValue]:
    """Every parameter's default value."""
    return {spec.name: spec.default for spec in schema}


def check_values(
    node: str, schema: Sequence[ParamSpec], overrides: Mapping[str, object]
) -> dict[str, ParamValue]:
    """Defaults overlaid with ``overrides``, each checked against its spec.

    An unknown name is an error: ROS would silently ignore a typo in a
    params file, and a typo in a gain is exactly what a user must hear about.
    """
    specs = spec_by_name(schema)
    values = defaults(schema)
    for name, raw in overrides.items():
        spec = specs.get(name)
        if spec is None:
            raise ConfigError(f"{node}: unknown parameter {name!r} (value {_show(raw)})")
        values[name] = spec.check(raw)
    return values


def markdown_table(node: str, schema: Sequence[ParamSpec]) -> str:
    """The parameter table for one node (docs/parameters.md), generated from its schema."""
    lines = [
        f"#### `{node}`",
        "",
        "| name | type | default | unit | range | dynamic | description |",
        "|---|---|---|---|---|---|---|",
    ]
    for spec in schema:
        default = spec.default
        if isinstance(default, tuple):
            shown = (
                "[" + ", ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in default) + "]"
            )
        elif isinstance(default, float):
            shown = f"{default:g}"
        else:
            shown = str(default).lower() if isinstance(default, bool) else str(default)
        if spec.choices:
            rng = " \\| ".join(spec.choices)
        elif spec.minimum is not None or spec.maximum is not None:
            lo = (
                ""
                if spec.minimum is None
                else (f"> {spec.minimum:g}" if spec.min_exclusive else f"≥ {spec.minimum:g}")
            )
            hi = "" if spec.maximum is None else f"≤ {spec.maximum:g}"
            rng = ", ".join(p for p in (lo, hi) if p)
        else:
            rng = ""
        lines.append(
            f"| `{spec.name}` | {spec.type.value} | `{shown}` | {spec.unit} | {rng} | "
            f"{'no' if spec.read_only else 'yes'} | {spec.description} |"
        )
    return "\n".join(lines)


def as_int(values: Mapping[str, ParamValue], name: str) -> int:
    value = values[name]
    assert isinstance(value, int) and not isinstance(value, bool), name
    return value


def as_float(values: Mapping[str, ParamValue], name: str) -> float:
    value = values[name]
    assert isinstance(value, (int, float)) and not isinstance(value, bool), name
    return float(value)


def as_bool(values: Mapping[str, ParamValue], name: str) -> bool:
    value = values[name]
    assert isinstance(value, bool), name
    return value


def as_str(values: Mapping[str, ParamValue], name: str) -> str:
    value = values[name]
    assert isinstance(value, str), name
    return value

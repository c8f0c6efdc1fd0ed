"""The fields of the parameter value types, written from ``schema.py``: do not edit.

``python -m precision_stage_ros.params.generate`` rewrites this file; a test fails
when it is not current. The checks and properties are in ``values.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

from .modes import ControlMode

__all__ = ["ControlMode", "ControllerFields", "StageFields"]


@dataclass(frozen=True, kw_only=True)
class StageFields:
    """The stage node's model parameters."""

    sample_rate_hz: float
    """Closed-loop sample rate (simulated time). [Hz]"""
    duration_s: float
    """Length of the run in simulated time. [s]"""
    mass_kg: float
    """True moving mass m. [kg]"""
    damping_n_s_per_m: float
    """True viscous damping b. [N·s/m]"""
    stiffness_n_per_m: float
    """True stiffness k. [N/m]"""
    coulomb_friction_n: float
    """True smooth Coulomb friction f_c. [N]"""
    friction_velocity_scale_m_per_s: float
    """Velocity scale v_s of the friction's tanh(v/v_s). [m/s]"""
    ripple_pitch_m: float
    """Spatial pitch p of the force ripple. [m]"""
    ripple_sin_n: tuple[float, ...]
    """True ripple sine coefficients, one per harmonic j: a_s,j sin(2πjx/p). [N]"""
    ripple_cos_n: tuple[float, ...]
    """True ripple cosine coefficients, one per harmonic j: a_c,j cos(2πjx/p). [N]"""
    disturbance_amplitude_n: float
    """Amplitude of the external disturbance d(t). [N]"""
    disturbance_frequency_hz: float
    """Frequency of the external disturbance. [Hz]"""
    encoder_resolution_m: float
    """Encoder quantisation step. [m]"""
    noise_sin_amplitudes_m: tuple[float, ...]
    """Deterministic sensor noise: amplitudes of its sine terms. [m]"""
    noise_sin_frequencies_hz: tuple[float, ...]
    """Deterministic sensor noise: frequencies of its sine terms. [Hz]"""
    noise_cos_amplitudes_m: tuple[float, ...]
    """Deterministic sensor noise: amplitudes of its cosine terms. [m]"""
    noise_cos_frequencies_hz: tuple[float, ...]
    """Deterministic sensor noise: frequencies of its cosine terms. [Hz]"""
    initial_position_m: float
    """True position at t = 0. [m]"""
    initial_velocity_m_per_s: float
    """True velocity at t = 0. [m/s]"""
    actuator_delay_samples: int
    """Computation and transport delay: the plant receives the command of sample k − n at sample
    k (0 N before the first n). 0: none. [samples]"""
    current_loop_bandwidth_hz: float
    """The current loop as a first-order lag of this −3 dB bandwidth between the (delayed)
    command and the force: f_k = β f_(k−1) + (1 − β) u_k, β = exp(−2π f_cl dt). 0: an ideal
    actuator. Below the Nyquist frequency. [Hz]"""
    flexible_mode_frequency_hz: float
    """One unmodelled flexible mode: a load body coupled to the motor body by a spring and a
    damper. The value is the coupled (free-free) resonance of the two bodies, f_r =
    √(k_s/μ)/2π with μ = m_motor·m_load/mass_kg. 0: a rigid stage. Below the Nyquist
    frequency. [Hz]"""
    flexible_mode_damping_ratio: float
    """ζ of the flexible mode: c_s = 2ζμ(2πf_r)."""
    flexible_mode_mass_ratio: float
    """The load's share of mass_kg, m_load/mass_kg, in (0, 1); the motor body has the rest, the
    force, friction, ripple, damping and stiffness."""
    flexible_modes: tuple[float, ...]
    """More flexible modes, as (frequency_hz, damping_ratio, mass_ratio) triples, [f₂, ζ₂, r₂,
    f₃, ζ₃, r₃, …]: each one more load body on its own spring and damper to the motor body, r
    its share of mass_kg. The frequencies are the coupled (free-free) resonances of all the
    bodies together, with flexible_mode_frequency_hz's if that is on; the springs are solved
    to give them exactly. Distinct, below the Nyquist frequency, and the loads' mass ratios
    sum below 1. [] adds none."""
    encoder_location: str
    """Which body the encoder (and stage/state) sees with a flexible mode: `motor` (collocated)
    or `load` (non-collocated)."""


@dataclass(frozen=True, kw_only=True)
class ControllerFields:
    """The controller node's model parameters."""

    mode: ControlMode
    """`adaptive` (Slotine–Li update) or `fixed` (θ̂ = θ₀ always)."""
    sample_rate_hz: float
    """Sample rate the controller assumes; must equal the stage's. [Hz]"""
    ripple_harmonics: int
    """Number N_h of ripple harmonics in the regressor (4 + 2·N_h terms)."""
    lambda_per_s: float
    """Filtered-error bandwidth λ in s = ė + λe. [1/s]"""
    ks_n_s_per_m: float
    """Damping feedback gain k_s on s. [N·s/m]"""
    adaptation_gains: tuple[float, ...]
    """Diagonal of Γ, one per estimate (4 + 2·N_h). [per estimate]"""
    adaptation_gain_scale: float
    """Γ is adaptation_gains times this: the commissioning step "enable adaptation at low gain"
    (e.g. 0.1), then raise it, live. 0 freezes θ̂ (with leakage still on)."""
    leakage_sigma_per_s: float
    """σ-leakage pulling θ̂ toward θ₀. [1/s]"""
    adaptation_dead_zone_m_per_s: float
    """Dead zone on the filtered error: no update of θ̂ (leakage included) while |s| is at or
    below this, where the encoder's noise and quantisation, not model error, drive s (the
    lesson's robustification, beside leakage). 0: off. [m/s]"""
    force_limit_n: float
    """Actuator force limit; adaptation freezes beyond it. [N]"""
    velocity_filter_cutoff_hz: float
    """Cut-off of the first-order low-pass on the differentiated encoder. [Hz]"""
    friction_velocity_scale_m_per_s: float
    """Velocity scale v_s of the friction regressor tanh(v̂/v_s). [m/s]"""
    ripple_pitch_m: float
    """Ripple pitch p used by the regressor. [m]"""
    initial_estimates: tuple[float, ...]
    """θ₀: initial and nominal estimates [m, b, k, f_c, a_s,1, a_c,1, ...]. [SI per estimate]"""
    lower_bounds: tuple[float, ...]
    """Projection lower bounds on θ̂. [SI per estimate]"""
    upper_bounds: tuple[float, ...]
    """Projection upper bounds on θ̂. [SI per estimate]"""
    slew_rate_limit_n_per_s: float
    """Largest rate of change of u between samples (on top of the force limit); adaptation
    freezes while it binds. [N/s]"""
    max_position_jump_m: float
    """Plausibility bound: an encoder sample further than this from the previous one is rejected
    as a fault. [m]"""
    safe_force_n: float
    """Force held while a sample is rejected or a fault is latched; |safe_force_n| must not
    exceed force_limit_n. [N]"""
    resume_ramp_s: float
    """Soft start: a controller that starts mid-run, or resumes after a fault reset, ramps its
    force in over this time (adaptation frozen). [s]"""
    fault_latch_count: int
    """Consecutive faults that latch the fault state (safe force until controller/reset_fault).
    [samples]"""
    excitation: str
    """A force d added at the plant input, u = u_c + d, after the law (the slew limit and θ̂'s
    update see u_c): `none`, or `multisine`, a periodic sum of sines on log-spaced lines of
    the period's FFT grid. Recorded per sample (controller/status `excitation_n`)."""
    excitation_amplitude_n: float
    """The multisine's peak |d| over a period. [N]"""
    excitation_min_hz: float
    """The lowest line, in (0, Nyquist); at least the grid's spacing sample_rate_hz /
    excitation_period_samples. [Hz]"""
    excitation_max_hz: float
    """The highest line, above excitation_min_hz and below Nyquist. [Hz]"""
    excitation_lines: int
    """Log-spaced lines over the band, each moved to the nearest bin of the period's FFT grid
    (lines that fall on one bin count once)."""
    excitation_period_samples: int
    """One period of the multisine (its grid: sample_rate_hz / this); a run with an excitation
    must last a whole number of periods. [samples]"""
    excitation_crest_optimised: bool
    """Lower the multisine's crest factor (peak/RMS), and so give each line more power for the
    same peak force: from the random phases, 100 rounds of clipping the period at 1.4 times
    its RMS and keeping only the lines' phases (measured: 2.9-4.0 down to 2.3-2.6 for 25 log-
    spaced lines). false: the random phases as drawn."""
    excitation_seed: int
    """The seed of the lines' random phases (uniform in [0, 2π))."""
    excitation_extra_lines_hz: tuple[float, ...]
    """Lines added to the log-spaced ones, each moved to the nearest bin: dense lines where the
    loop is sharp (a mode, a crossover, a peak of |S|; verify places them from the model).
    Entries <= 0 are none (the default [0.0]: rclpy types an empty default as a byte array).
    [Hz]"""
    excitation_realizations: int
    """Random-phase realizations of the multisine, one after another, each for
    excitation_realization_periods periods (realization r draws its phases from
    excitation_seed + r): the spread of the response between realizations is the nonlinear
    distortion, the spread between a realization's periods the noise (Pintelon & Schoukens'
    robust method). 1: every period the same."""
    excitation_realization_periods: int
    """How many periods each realization lasts, its first the transient after the phases change
    (so at least 3: one transient and two steady periods, the least a noise estimate needs).
    Only with excitation_realizations > 1. [periods]"""
    reference_amplitudes_m: tuple[float, ...]
    """Multisine reference: amplitude of each sine component. [m]"""
    reference_frequencies_hz: tuple[float, ...]
    """Multisine reference: frequency of each sine component. [Hz]"""
    reference_velocity_m_per_s: float
    """A constant-velocity ramp added to the reference, q_d = v t + Σ A_i sin(ω_i t): measured at
    constant velocity, friction is a constant force and the loop is linear (verify's default
    operating point). 0: none. [m/s]"""
    max_velocity_m_per_s: float
    """The reference's peak |q̇_d| may not exceed this (inf: no limit). [m/s]"""
    max_acceleration_m_per_s2: float
    """The reference's peak |q̈_d| may not exceed this (inf: no limit). [m/s²]"""
    max_jerk_m_per_s3: float
    """The reference's peak |q⃛_d| may not exceed this (inf: no limit). [m/s³]"""
    travel_min_m: float
    """The reference, and the stage's initial position, may not go below this (-inf: no limit).
    [m]"""
    travel_max_m: float
    """The reference, and the stage's initial position, may not go above this (inf: no limit).
    [m]"""
    reference_ramp_start_m: float
    """Where the ramp starts: q_d = q_0 + v t + Σ A_i sin(ω_i t) (verify centres the ramp on the
    travel). Only with a ramp (reference_velocity_m_per_s ≠ 0). [m]"""

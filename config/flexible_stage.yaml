# The benchmark's stage made real: a flexible mode above the loop's crossover and a
# current loop with one sample of delay, and the controller's multisine excitation
# for frequency-response measurement (docs/architecture.md; README, verify).
#   precision-stage verify --params-file config/flexible_stage.yaml
#   precision-stage simulate --params-file config/flexible_stage.yaml --mcap run.mcap
#   precision-stage frf run.mcap --plot frf.png
# Every value is in SI units, named in the parameter. Doubles are written with
# a decimal point, because ROS types `2` as an integer.
stage:
  ros__parameters:
    sample_rate_hz: 10000.0
    # Whole periods of the excitation (3 s each): one transient, four steady.
    duration_s: 15.0
    # True plant: m q'' + b q' + k q + f_c tanh(q'/v_s) + ripple(q) = u + d(t)
    mass_kg: 0.65
    damping_n_s_per_m: 18.0
    stiffness_n_per_m: 250.0
    coulomb_friction_n: 0.55
    friction_velocity_scale_m_per_s: 2.0e-4
    ripple_pitch_m: 5.0e-3
    ripple_sin_n: [0.32]
    ripple_cos_n: [-0.20]
    disturbance_amplitude_n: 0.04
    disturbance_frequency_hz: 73.0
    # Encoder: 10 nm counts of (x + 4 nm sin(2π·997t) + 2 nm cos(2π·619t))
    encoder_resolution_m: 1.0e-8
    noise_sin_amplitudes_m: [4.0e-9]
    noise_sin_frequencies_hz: [997.0]
    noise_cos_amplitudes_m: [2.0e-9]
    noise_cos_frequencies_hz: [619.0]
    initial_position_m: 0.0
    initial_velocity_m_per_s: 0.0
    # What the rigid benchmark leaves out: the load rides on the motor through a
    # spring (coupled resonance 250 Hz, ζ 0.02, 30 % of the mass), and the force
    # comes through a 1 kHz current loop one sample late.
    flexible_mode_frequency_hz: 250.0
    flexible_mode_damping_ratio: 0.02
    flexible_mode_mass_ratio: 0.3
    encoder_location: motor
    current_loop_bandwidth_hz: 1000.0
    actuator_delay_samples: 1

controller:
  ros__parameters:
    mode: adaptive
    sample_rate_hz: 10000.0
    ripple_harmonics: 1
    lambda_per_s: 300.0
    ks_n_s_per_m: 55.0
    # Γ and the estimates are ordered [m, b, k, f_c, a_s,1, a_c,1]
    adaptation_gains: [200.0, 5000.0, 500.0, 2000.0, 400.0, 400.0]
    leakage_sigma_per_s: 0.05
    force_limit_n: 25.0
    velocity_filter_cutoff_hz: 400.0
    friction_velocity_scale_m_per_s: 2.0e-4
    ripple_pitch_m: 5.0e-3
    initial_estimates: [0.45, 10.0, 180.0, 0.20, 0.0, 0.0]
    lower_bounds: [0.20, 0.0, 50.0, 0.0, -1.0, -1.0]
    upper_bounds: [1.20, 50.0, 500.0, 1.5, 1.0, 1.0]
    reference_amplitudes_m: [4.0e-4, 1.5e-4]
    reference_frequencies_hz: [2.0, 5.0]
    # A multisine at the plant input: 60 lines from 3 Hz to 2 kHz on the 1/3 Hz grid
    # of a 3 s period, 0.3 N peak; the lines on whole hertz (the reference's 1 Hz
    # fundamental and its harmonics) are left out.
    excitation: multisine
    excitation_amplitude_n: 0.3
    excitation_min_hz: 3.0
    excitation_max_hz: 2000.0
    excitation_lines: 60
    excitation_period_samples: 30000

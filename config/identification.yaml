# The benchmark's stage under a reference rich enough to identify every estimate
# (issue 27): three sines (0.7, 2.3 and 6.1 Hz; ±12 mm, 0.12 m/s, 2.2 m/s² at peak) so that
# the mass sees acceleration, the damping velocity, the stiffness a position that is not
# the ripple's (the travel spans 2.4 pitches: over the benchmark's ±0.5 mm, q and
# sin(2πq/p) are one direction), and the ripple several pitches. 30 s, leakage off.
#   precision-stage simulate --params-file config/identification.yaml --mode adaptive --mcap id.mcap
#   precision-stage analyze id.mcap --plot id.png     # every estimate: identified
# Measured (2026-12-21): every final estimate within 1.7 % of the true plant (mass 0.6388
# against 0.65; the rest within 0.3 %). Two choices make that so, beyond the reference:
# - the gains of the damping and the stiffness are raised (their regressors, q̇_r and q,
#   are small in SI: 1e5 and 2e6 give them 10 and 9 adaptation time constants in 30 s);
# - the velocity filter's cut-off is 4 kHz: at 400 Hz its lag biased the mass to 0.590
#   (-9 %), at 2 kHz to 0.634 (-2.5 %).
# The worst plant the bounds allow needs 13.1 N for this reference, of the 25 N limit
# (reference conditioning; the stiffness term dominates).
stage:
  ros__parameters:
    duration_s: 30.0

controller:
  ros__parameters:
    mode: adaptive
    velocity_filter_cutoff_hz: 4000.0
    reference_amplitudes_m: [8.0e-3, 3.0e-3, 1.0e-3]
    reference_frequencies_hz: [0.7, 2.3, 6.1]
    leakage_sigma_per_s: 0.0
    adaptation_gains: [200.0, 100000.0, 2000000.0, 2000.0, 400.0, 400.0]

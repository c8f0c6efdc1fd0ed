# Acceptance limits for the benchmark scenario (config/benchmark.yaml), checked by
#   precision-stage check LOG.mcap --spec config/acceptance.yaml
#   precision-stage sweep ... --spec config/acceptance.yaml
# The adaptive run passes them and the fixed run fails them (RMS and peak error,
# settling time, the first reference line): the lesson's claim as an acceptance test.
# Every limit is a largest allowed value.

window_start_s: 0.2         # RMS and peak error from here on (the benchmark's settling time)
settling_band_um: 25.0      # settling time: from when on |e| stays within this band
rms_force_window_s: 0.1     # the RMS force (thermal load) over this moving window

limits:
  rms_error_um: 10.0
  peak_error_um: 30.0
  settling_time_s: 0.5
  max_force_n: 3.0          # below the 5 N force limit, with margin
  saturation_duty: 0.0      # the benchmark never saturates
  rms_force_n: 1.5          # the motor's continuous force, say
  line_disturbance_um: 1.0
  line_reference_1_um: 10.0
  pinned_estimates: 0

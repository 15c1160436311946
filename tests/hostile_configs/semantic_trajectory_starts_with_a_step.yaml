# Phased sines without any soft start: a step on arming.
extends: ../../configs/emulated-rig.yaml
trajectory:
  kind: sines
  sine_amplitudes_m: [0.1, 0.05]
  sine_frequencies_hz: [0.2, 0.5]
  sine_phases_rad: [1.0, 0.5]
  ramp_coefficient: 0.0

# Another trajectory: two sines (0.4 m at 0.25 Hz, 0.1 m at 0.8 Hz), richer
# in frequencies than the paper's single sine; peak speed ~1.1 m/s keeps
# the halved valve of cases 2 and 4 inside its +-10 V.
extends: ../emulated-rig.yaml
name: robustness-trajectory-sines
trajectory:
  kind: sines
  sine_amplitudes_m: [0.4, 0.1]
  sine_frequencies_hz: [0.25, 0.8]
  sine_phases_rad: [0.0, 0.0]

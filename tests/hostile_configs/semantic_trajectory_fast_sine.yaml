# ±1 m at 10 Hz: 63 m/s.
extends: ../../configs/emulated-rig.yaml
trajectory: {amplitude_m: 1.0, frequency_hz: 10.0}

# ±2 m inside a ±1.4 m envelope.
extends: ../../configs/emulated-rig.yaml
trajectory: {amplitude_m: 2.0}

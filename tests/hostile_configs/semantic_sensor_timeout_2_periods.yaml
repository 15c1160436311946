# Two loop periods: one late sample faults the rig.
extends: ../../configs/emulated-rig.yaml
supervisor: {sensor_timeout_s: 0.002}

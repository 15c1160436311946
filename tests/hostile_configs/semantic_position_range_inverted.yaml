# position_min_m > position_max_m: it could never arm.
extends: ../../configs/emulated-rig.yaml
supervisor: {position_min_m: 1.0, position_max_m: -1.0}

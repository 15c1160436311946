# An empty position range.
extends: ../../configs/emulated-rig.yaml
supervisor: {position_min_m: 0.3, position_max_m: 0.3}

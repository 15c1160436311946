# pressure_min_pa > pressure_max_pa.
extends: ../../configs/emulated-rig.yaml
supervisor: {pressure_min_pa: 9.0e6, pressure_max_pa: 1.0e5}

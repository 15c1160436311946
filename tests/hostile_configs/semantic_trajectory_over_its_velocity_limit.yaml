# The rig template, a 2 cm move in 1 s: 4.4 cm/s over 2 cm/s.
extends: ../../configs/rig.yaml
trajectory: {distance_m: 0.02, move_time_s: 1.0}

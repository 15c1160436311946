# The rig template, 2 mm in 0.3 s: 0.17 m/s² over 0.1 m/s².
extends: ../../configs/rig.yaml
trajectory: {distance_m: 0.002, move_time_s: 0.3}

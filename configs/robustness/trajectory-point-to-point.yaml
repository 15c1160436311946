# Another trajectory: 0.8 m moves of 1.5 s with 1 s dwells.  The dwells
# leave the regressors unexcited: the estimates must not drift there.
extends: ../emulated-rig.yaml
name: robustness-trajectory-point-to-point
trajectory:
  kind: point_to_point
  distance_m: 0.8
  move_time_s: 1.5
  dwell_s: 1.0

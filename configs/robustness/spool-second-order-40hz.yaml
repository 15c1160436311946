# A slow servo valve: second-order spool, 40 Hz, damping 0.7, and the
# controller is told so (model.spool_*): the loop-shaping rule lowers the
# gains until the force loop keeps its phase margin.  Criterion of the
# issue: no limit cycle; the paper's figure is kept here as well.
extends: ../emulated-rig.yaml
name: robustness-spool-40hz
plant:
  spool_order: second
  spool_bandwidth_hz: 40.0
  spool_damping: 0.7
model:
  spool_order: second
  spool_bandwidth_hz: 40.0
  spool_damping: 0.7

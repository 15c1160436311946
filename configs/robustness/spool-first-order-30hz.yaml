# A proportional valve modelled as a first-order lag at 30 Hz, told.
extends: ../emulated-rig.yaml
name: robustness-spool-first-30hz
plant:
  spool_order: first
  spool_bandwidth_hz: 30.0
model:
  spool_order: first
  spool_bandwidth_hz: 30.0

# A common servo valve: second-order spool, 80 Hz, damping 0.7, told.
extends: ../emulated-rig.yaml
name: robustness-spool-80hz
plant:
  spool_order: second
  spool_bandwidth_hz: 80.0
  spool_damping: 0.7
model:
  spool_order: second
  spool_bandwidth_hz: 80.0
  spool_damping: 0.7

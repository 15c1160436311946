# The controller is told of a latency that is not there (off by one the
# other way): stable and bounded is the criterion.
extends: ../emulated-rig.yaml
name: robustness-latency-0-told-1
model:
  sensor_latency_cycles: 1
robustness:
  expect: bounded
  bounded_error_m: 3.0e-3
  note: latency off by one cycle (told one, is none)

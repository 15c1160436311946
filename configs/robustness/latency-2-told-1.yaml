# Two periods of sensor latency, told one: stable and bounded.
extends: ../emulated-rig.yaml
name: robustness-latency-2-told-1
sensors:
  latency_samples: 2
model:
  sensor_latency_cycles: 1
robustness:
  expect: bounded
  bounded_error_m: 3.0e-3
  note: latency off by one cycle (told one, is two)

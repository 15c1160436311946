# Two periods of sensor latency, told (in seconds, to show that form).
extends: ../emulated-rig.yaml
name: robustness-sensor-latency-2
sensors:
  latency_samples: 2
model:
  sensor_latency_cycles: 0
  sensor_latency_s: 2.0e-3

# Every sensor sample one loop period old when it arrives, and the
# controller told so (model.sensor_latency_cycles): the predictor bridges it.
extends: ../emulated-rig.yaml
name: robustness-sensor-latency-1
sensors:
  latency_samples: 1
model:
  sensor_latency_cycles: 1

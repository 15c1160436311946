# One period of sensor latency the controller is not told about.  The
# reference is compared with a position 1 ms old, so the true error is about
# velocity x 1 ms (1 mm at 1 m/s) and no controller can see it: the
# criterion is "stable and bounded", not the paper's figure.
extends: ../emulated-rig.yaml
name: robustness-latency-1-told-0
sensors:
  latency_samples: 1
robustness:
  expect: bounded
  bounded_error_m: 3.0e-3
  note: latency off by one cycle (not told)

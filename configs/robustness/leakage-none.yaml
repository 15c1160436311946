# No leakage at all: the estimate has a reason to sit on its lower bound (0).
extends: ../emulated-rig.yaml
name: robustness-leakage-none
plant:
  leakage_m5_n_s: 0.0

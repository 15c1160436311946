# Cross-port leakage 3 x the paper's (2.1e-11 m^5/(N s)).
extends: ../emulated-rig.yaml
name: robustness-leakage-high
plant:
  leakage_m5_n_s: 2.1e-11

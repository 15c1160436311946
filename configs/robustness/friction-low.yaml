# Viscous and Coulomb friction at 0.2 x the paper's (16 N s/m, 2 N).
extends: ../emulated-rig.yaml
name: robustness-friction-low
plant:
  viscous_damping_n_s_m: 16.0
  coulomb_friction_n: 2.0

# Viscous and Coulomb friction at 5 x the paper's (400 N s/m, 50 N): outside
# the paper's theta bounds, inside the rig's physical ones.
extends: ../emulated-rig.yaml
name: robustness-friction-high
plant:
  viscous_damping_n_s_m: 400.0
  coulomb_friction_n: 50.0

# The moving mass 60 % above the controller's model (64 kg for 40 kg).
extends: ../emulated-rig.yaml
name: robustness-mass-heavy
plant:
  mass_kg: 64.0

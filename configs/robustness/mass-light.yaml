# The moving mass 40 % below the controller's model (24 kg for 40 kg); the
# controller estimates it (indirect.estimate_mass) and is not told.
extends: ../emulated-rig.yaml
name: robustness-mass-light
plant:
  mass_kg: 24.0

# Oil stiffness 1.5 x the model's.
extends: ../emulated-rig.yaml
name: robustness-bulk-modulus-high
plant:
  bulk_modulus_pa: 3.0e8

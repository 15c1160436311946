# Oil stiffness half the model's (air in the oil, soft hoses): 1e8 Pa for 2e8.
extends: ../emulated-rig.yaml
name: robustness-bulk-modulus-low
plant:
  bulk_modulus_pa: 1.0e8

# The paper's idealised flag on a real-time subcommand: a simulation takes it.
extends: ../../configs/emulated-rig.yaml
controllers:
  valve_unlimited: true

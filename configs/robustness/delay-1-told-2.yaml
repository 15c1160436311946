# The command acts one cycle late, the controller believes two.
extends: ../emulated-rig.yaml
name: robustness-delay-1-told-2
model:
  command_delay_cycles: 2

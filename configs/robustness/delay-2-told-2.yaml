# Two cycles of command delay, told.
extends: ../emulated-rig.yaml
name: robustness-delay-2
loop:
  command_delay_cycles: 2
model:
  command_delay_cycles: 2

# The command acts two cycles late (the emulator adds one), the controller
# believes one: a mistaken command delay.
extends: ../emulated-rig.yaml
name: robustness-delay-2-told-1
loop:
  command_delay_cycles: 2
model:
  command_delay_cycles: 1

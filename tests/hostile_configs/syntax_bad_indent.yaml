name: rig
loop:
  period_s: 1.0e-3
 command_delay_cycles: 1

# 0.5 V is 25 % of a 2 V valve: a motion command.
extends: ../../configs/emulated-rig.yaml
controllers:
  arcnn: {valve_limit_v: 2.0}
  pid: {valve_limit_v: 2.0}
supervisor: {safe_command_v: 0.5}

# PID's valve limit 0 (= none) while ARCNN has one.
extends: ../../configs/emulated-rig.yaml
controllers:
  pid: {valve_limit_v: 0.0}

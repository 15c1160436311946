# Two sample periods: one late frame centres the valve.
extends: ../../configs/emulated-rig.yaml
emulator: {command_timeout_s: 0.002}

# A command timeout of 1 µs: the valve centres between two frames.
extends: ../../configs/emulated-rig.yaml
emulator: {command_timeout_s: 1.0e-6}

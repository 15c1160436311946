# The emulator's fail-safe valve at 10 V.
extends: ../../configs/emulated-rig.yaml
emulator: {safe_command_v: 10}

# -0.4 V on a plant whose valve saturates at 2 V.
extends: ../../configs/emulated-rig.yaml
plant: {valve_input_limit_v: 2.0}
emulator: {safe_command_v: -0.4}

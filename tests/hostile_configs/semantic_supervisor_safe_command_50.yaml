# A 'safe' command of 50 V.
extends: ../../configs/emulated-rig.yaml
supervisor: {safe_command_v: 50}

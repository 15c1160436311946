# SYNC on VALVE_COMMAND's ID.
extends: ../../configs/emulated-rig.yaml
layout:
  can_ids: {sync: 0x201}

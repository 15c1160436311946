# VALVE_COMMAND moved onto SENSOR_POSITION's CAN ID.
extends: ../../configs/emulated-rig.yaml
layout:
  can_ids: {valve: 0x181}

# Two frames moved onto one new ID.
extends: ../../configs/emulated-rig.yaml
layout:
  can_ids: {valve: 0x300, pressure: 0x300}

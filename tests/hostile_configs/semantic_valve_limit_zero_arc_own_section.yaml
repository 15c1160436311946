# ARC with its own section, which gives no valve limit.
extends: ../../configs/emulated-rig.yaml
controllers:
  arc_from_arcnn: false
  arc: {k1: 100.0}

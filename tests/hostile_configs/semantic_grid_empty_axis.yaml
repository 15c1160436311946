# A grid axis without values.
extends: ../../configs/emulated-rig.yaml
controllers:
  arcnn:
    network:
      grid: [[], [-1.0, 1.0]]

# The same centre twice.
extends: ../../configs/emulated-rig.yaml
controllers:
  arcnn:
    network:
      grid: []
      centres: [[0.0, 0.0], [0.5, 0.5], [0.0, 0.0]]

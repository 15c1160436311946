# A grid axis out of order.
extends: ../../configs/emulated-rig.yaml
controllers:
  arcnn:
    network:
      grid: [[-1.0, 0.333, -0.333, 1.0], [-1.0, -0.333, 0.333, 1.0]]

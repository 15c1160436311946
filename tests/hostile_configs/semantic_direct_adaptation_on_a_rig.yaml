# The paper's direct adaptation (it diverges on a CAN rig) for `control`.
extends: ../../configs/emulated-rig.yaml
controllers:
  arcnn:
    adaptation: direct
    indirect: null
    network: {channel: none}

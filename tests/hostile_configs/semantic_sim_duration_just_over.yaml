# 2000.5 s at 1 kHz: just over the 2 M samples.
extends: ../../configs/emulated-rig.yaml
sim: {duration_s: 2000.5}

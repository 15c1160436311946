# 999999 s at 1 kHz: 142 GiB of samples.
extends: ../../configs/emulated-rig.yaml
sim: {duration_s: 999999}

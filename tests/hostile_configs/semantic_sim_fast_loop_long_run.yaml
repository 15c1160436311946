# 100 kHz for 25 s: 2.5 M samples.
extends: ../../configs/emulated-rig.yaml
loop: {period_s: 1.0e-5, spin_margin_s: 0.0}
sim: {duration_s: 25.0}

# 5 kHz over 1 Mbit/s.
extends: ../../configs/emulated-rig.yaml
loop: {period_s: 2.0e-4, spin_margin_s: 5.0e-5}

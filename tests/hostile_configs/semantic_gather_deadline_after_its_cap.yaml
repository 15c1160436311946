# Sensor gather deadline past its cap.
extends: ../../configs/emulated-rig.yaml
node: {gather_deadline_fraction: 0.9, gather_cap_fraction: 0.7}

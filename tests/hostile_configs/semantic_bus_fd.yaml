# CAN FD, whose load is not modelled.
extends: ../../configs/emulated-rig.yaml
bus: {fd: true}

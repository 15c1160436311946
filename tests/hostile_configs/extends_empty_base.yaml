extends: [../../configs/emulated-rig.yaml, bases/empty.yaml]
name: rig

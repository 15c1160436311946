extends: ../../../configs/emulated-rig.yaml
name: chain-9

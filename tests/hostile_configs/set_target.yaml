# A valid configuration: the --set cases in expected/reader.yaml make it hostile.
extends: ../../configs/emulated-rig.yaml
name: set-target

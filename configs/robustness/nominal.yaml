# The default rig as it is: the reference row of the suite.
extends: ../emulated-rig.yaml
name: robustness-nominal

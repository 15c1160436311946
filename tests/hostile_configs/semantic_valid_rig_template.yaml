# A valid configuration (the rig template): the entries make the
# command line hostile.
extends: ../../configs/rig.yaml
name: rig-template-copy

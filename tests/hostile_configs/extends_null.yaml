extends:
name: rig

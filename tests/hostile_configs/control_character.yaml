name: rig[31m

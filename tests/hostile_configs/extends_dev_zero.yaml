extends: /dev/zero
name: rig

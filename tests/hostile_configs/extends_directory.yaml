extends: bases
name: rig

extends: bases/no-such-file.yaml
name: rig

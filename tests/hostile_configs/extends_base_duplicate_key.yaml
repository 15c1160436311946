extends: bases/duplicate.yaml
name: rig

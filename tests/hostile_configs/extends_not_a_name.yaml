extends: {file: base.yaml}
name: rig

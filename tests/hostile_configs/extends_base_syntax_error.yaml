extends: bases/syntax_error.yaml
name: rig

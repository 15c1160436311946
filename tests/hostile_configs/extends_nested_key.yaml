# extends only works at the top; inside a section it is an unknown key.
name: rig
plant:
  extends: ../../configs/paper.yaml

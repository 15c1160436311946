name: rig
controllers:
  arcnn:
    k1: 250.0
    k2: 400.0
    k1: 2.5

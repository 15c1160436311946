name: rig
controllers:
  arcnn:
    network:
      centres:
        - {x: 1, x: 2}

name: rig
plant:
  "mass_kg\nsecond line of the key": 40.0

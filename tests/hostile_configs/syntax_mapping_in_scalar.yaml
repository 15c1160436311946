name: rig
plant:
  mass_kg: 40.0: 50.0

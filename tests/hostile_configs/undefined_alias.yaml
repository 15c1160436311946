name: rig
plant:
  mass_kg: *mass

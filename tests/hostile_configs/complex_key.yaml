name: rig
plant:
  ? [mass_kg, area1_m2]
  : 40.0

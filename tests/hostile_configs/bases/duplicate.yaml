plant:
  mass_kg: 40.0
  mass_kg: 80.0

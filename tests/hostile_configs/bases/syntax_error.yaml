plant:
  mass_kg: [40.0

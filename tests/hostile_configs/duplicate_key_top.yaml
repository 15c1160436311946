name: rig
plant:
  mass_kg: 40.0
loop:
  period_s: 1.0e-3
plant:
  mass_kg: 4000.0

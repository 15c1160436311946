name: rig
loop:
  period_s: [1.0e-3, 2.0e-3
plant:
  mass_kg: 40.0

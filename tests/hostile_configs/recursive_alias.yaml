name: rig
plant: &p
  mass_kg: 40.0
  self: *p

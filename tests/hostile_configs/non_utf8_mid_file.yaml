# A truncated multi-byte sequence on line 5.
name: rig
plant:
  mass_kg: 40.0
  spool_order: â‚

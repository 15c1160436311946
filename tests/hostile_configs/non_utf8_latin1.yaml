# Latin-1 text: the e-acute below is one byte 0xe9.
name: café-rig
loop:
  period_s: 1.0e-3

# 'k1' and "k1" are the same key.
name: rig
controllers:
  pid:
    'kp': 200.0
    "kp": 2.0e6

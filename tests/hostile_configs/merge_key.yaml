name: rig
defaults: &defaults
  k1: 250.0
  k2: 400.0
controllers:
  arcnn:
    <<: *defaults
    k3: 50.0

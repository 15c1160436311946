name: rig
plant: !include other.yaml

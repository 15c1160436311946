extends: ../extends_cycle_a.yaml
name: cycle-b

extends: bases/cycle_b.yaml
name: cycle-a

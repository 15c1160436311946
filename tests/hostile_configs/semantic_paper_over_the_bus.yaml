# The paper's delay-free loop over a bus.
extends: ../../configs/paper.yaml
name: paper-on-a-bus

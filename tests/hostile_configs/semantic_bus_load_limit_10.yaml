# A 10 % budget for a 45 % schedule.
extends: ../../configs/emulated-rig.yaml
bus: {bus_load_limit_pct: 10.0}

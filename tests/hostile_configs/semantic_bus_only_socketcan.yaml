# Only a bus: the dataclass defaults are the paper's (no valve limit, direct
# adaptation, ±1 m sine): refused, not run.
bus: {interface: socketcan, channel: can0}

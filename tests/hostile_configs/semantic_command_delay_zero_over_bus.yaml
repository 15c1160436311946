# No command delay with sim.transport: bus.
extends: ../../configs/emulated-rig.yaml
loop: {command_delay_cycles: 0}

"""The real-time machinery: pacer, histograms, housekeeping, RT set-up, sd_notify, the daemons.

Floor 4, beside simulation: may import the node, the control maths, the
configuration and drivers.  The controller daemon (:mod:`runtime.rt.daemon`)
imports neither numpy, the simulator nor the plant emulator; only the plant
daemon and ``run`` (:mod:`runtime.rt.plant_daemon`, :mod:`runtime.rt.emulated`)
load the emulator.
"""

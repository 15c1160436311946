"""The controller as a CAN node: gather sensor frames, supervise, control, send the command.

Shared by lockstep simulation and the real-time daemon, which differ only in
the clock and the wait they inject.  Floor 3: may import the control maths,
:mod:`runtime.frames`, :mod:`runtime.errors` and drivers' link contract;
never the simulator, the daemons or the plant emulator.
"""

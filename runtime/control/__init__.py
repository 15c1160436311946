"""The control maths: controllers, estimators, network, trajectories, supervisor.

Numbers in, numbers out: no I/O, no clock, no logging, no numpy.  Modules
here may import the standard library, :mod:`runtime.errors` and each other,
nothing else (tests/test_layers.py enforces it).  The CAN node, lockstep
simulation and the real-time daemon all run these very objects.
"""

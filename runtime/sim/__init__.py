"""Simulation and reporting: direct and lockstep closed loops, metrics, tables, figures.

Floor 4: may import the node, the plant emulator, the control maths, the
configuration and drivers (lockstep opens in-process buses); numpy and
matplotlib live here.  Nothing below imports it, and the real-time
controller daemon never does.
"""

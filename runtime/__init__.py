"""arcnn-hil: a hardware-in-the-loop controller runtime over CAN for one servo axis.

Floors, from the ground up (nothing imports upward; tests/test_layers.py checks it):

1. :mod:`runtime.errors`, :mod:`runtime.threads` (standard library only), :mod:`runtime.control` (pure maths), ``drivers/`` (python-can)
2. :mod:`runtime.frames` (this rig's frames and ports), :mod:`runtime.config`,
   ``plant_emulator/``, :mod:`runtime.record` (run records: signal log, summary, folders)
3. :mod:`runtime.node` (the controller CAN node)
4. :mod:`runtime.sim` (simulation, reports) and :mod:`runtime.rt` (real time, daemons)
5. :mod:`runtime.cli` (arguments) and :mod:`runtime.app` (exit codes, loading)
"""

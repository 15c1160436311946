"""The closed-loop results are bit-identical to the stored fingerprint (tests/fingerprint.json).

Every controller × disturbance case, over the bus (lockstep) and direct, 2 s
each on configs/emulated-rig.yaml: the sha256 of the whole signal table and of
the command sequence, and the metrics to 17 digits.  Speed-ups of the bus, the
nodes, the ports or the plant must not move a bit.

When the results change *on purpose* (a controller, the plant model, the
codec or the default configuration changed), regenerate the fingerprint with
one command and commit it with the change that caused it::

    python3 benchmarks/fingerprint.py --write

(``--write --full`` also refreshes the 20 s 12-run table part, which this test
does not check; ``python3 benchmarks/fingerprint.py --full`` compares it.)
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import fingerprint  # noqa: E402


def test_results_match_the_stored_fingerprint():
    stored = json.loads(fingerprint.STORE.read_text())
    now = fingerprint.compute(full=False)
    diffs = fingerprint.differences(stored, now, "short")
    assert not diffs, ("results differ from tests/fingerprint.json (if intended, regenerate with "
                       "`python3 benchmarks/fingerprint.py --write`):\n" + "\n".join(diffs[:30]))


def test_the_fingerprint_sees_one_changed_bit():
    """The comparison itself: one ulp in one sample of one run is a difference."""
    import numpy as np

    from runtime.config.tree import load_config
    from runtime.sim.runs import simulate

    cfg = fingerprint.short_config(load_config(), 0.2)
    r = simulate(cfg, "pid", 1, "direct")
    before = fingerprint.run_fingerprint(r)
    i = r.columns.index("command_v")
    r.signals[100, i] = np.nextafter(r.signals[100, i], np.inf)
    after = fingerprint.run_fingerprint(r)
    diffs = fingerprint.differences({"short": {"x": before}}, {"short": {"x": after}}, "short")
    assert diffs == ["x: commands_sha256 differs", "x: signals_sha256 differs"]


def test_virtual_and_arcnn_inproc_give_the_same_bits():
    """bus.in_process_interface selects the bus lockstep runs on; the results do not depend on it."""
    import dataclasses

    from runtime.config.tree import load_config
    from runtime.sim.runs import simulate

    cfg = fingerprint.short_config(load_config(), 0.5)
    virtual = dataclasses.replace(cfg, bus=dataclasses.replace(cfg.bus, in_process_interface="virtual"))
    assert cfg.bus.in_process_interface == "arcnn_inproc"
    a = fingerprint.run_fingerprint(simulate(cfg, "arcnn", 4, "bus"))
    b = fingerprint.run_fingerprint(simulate(virtual, "arcnn", 4, "bus"))
    assert a == b


def test_generated_rk4_is_the_generic_one_bit_for_bit():
    """plant_emulator.model: the generated step against step_generic, every case, with and without
    the valve limit, from states that reach both end-stops and both flow directions."""
    import math

    from plant_emulator.config import PlantParams
    from plant_emulator.model import HydraulicAxis

    for case in (1, 2, 3, 4):
        for limit in (0.0, 3.0):
            p = PlantParams(valve_input_limit_v=limit, substeps=3, stroke_min_m=-0.05, stroke_max_m=0.05)
            fast, ref = HydraulicAxis(p, case), HydraulicAxis(p, case)
            assert fast._fast_step is not None
            hit_stop = False
            for k in range(3000):
                u = 8.0 * math.sin(k * 3e-3) + 0.5 * math.sin(k * 0.05)
                fast.step(u, 1e-3)
                ref.step_generic(u, 1e-3)
                state = (fast.y, fast.v, fast.p1, fast.p2, fast.t, fast.last_valve_input)
                assert state == (ref.y, ref.v, ref.p1, ref.p2, ref.t, ref.last_valve_input), (case, limit, k)
                hit_stop |= abs(fast.y) == 0.05
            assert hit_stop
    # Spool dynamics or a load force take the generic loop.
    assert HydraulicAxis(PlantParams(spool_order="first"))._fast_step is None
    assert HydraulicAxis(PlantParams(), load_force=lambda y, v, t: 1.0)._fast_step is None

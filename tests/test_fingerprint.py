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

#!/usr/bin/env python3
"""Fingerprint of the closed-loop results: proof that a speed-up changed no bit.

    python3 benchmarks/fingerprint.py            # compare with tests/fingerprint.json (exit 1 if different)
    python3 benchmarks/fingerprint.py --write    # regenerate tests/fingerprint.json
    python3 benchmarks/fingerprint.py --full     # also the 12-run table of 20 s runs (slow, ~30 s CPU)

``short``: every controller × disturbance case × transport (bus, direct),
``SHORT_S`` seconds each on configs/emulated-rig.yaml: the sha256 of the whole
signal table (every column, float64 little-endian, row-major), the sha256 of
the command column alone (so a diff says whether the commands or only a
recorded signal moved), and the metrics (floats to 17 significant digits,
``wall_time_s`` left out).  tests/test_fingerprint.py checks this part.

``table`` (``--full``): the metrics of the 12-run table (20 s, bus), the
table ``arcnn-hil sim --controller all --case all`` prints, and the sha256 of
each run's signals.  Written with ``--write --full``; checked with ``--full``.

The results legitimately change when the controllers, the plant model, the
codec resolution or the default configuration change: then regenerate with
``--write`` (and ``--full`` if the table part should follow) and say so in
the commit.  A speed-up must leave the file as it is.
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

STORE = ROOT / "tests" / "fingerprint.json"
SHORT_S = 2.0
TRANSPORTS = ("bus", "direct")


def _float17(x):
    if isinstance(x, float):
        return format(x, ".17g")
    return x


def run_fingerprint(result) -> dict:
    """What one run is identified by (see the module doc)."""
    import numpy as np

    sig = np.ascontiguousarray(result.signals, dtype="<f8")
    u = np.ascontiguousarray(result.column("command_v"), dtype="<f8")
    metrics = {k: _float17(v) for k, v in sorted(result.metrics.items()) if k != "wall_time_s"}
    return {
        "rows": int(sig.shape[0]),
        "columns": list(result.columns),
        "signals_sha256": hashlib.sha256(sig.tobytes()).hexdigest(),
        "commands_sha256": hashlib.sha256(u.tobytes()).hexdigest(),
        "metrics": metrics,
    }


def short_config(cfg, seconds: float = SHORT_S):
    sim = dataclasses.replace(cfg.sim, duration_s=seconds, steady_start_s=seconds / 2)
    return dataclasses.replace(cfg, sim=sim)


def compute(full: bool = False, jobs: int | None = None) -> dict:
    from runtime.config.tree import load_config
    from runtime.sim.direct import CASES, CONTROLLERS
    from runtime.sim.runs import run_many

    cfg = load_config()
    runs = [(c, k) for k in CASES for c in CONTROLLERS]
    out: dict = {"config": "configs/emulated-rig.yaml", "short_s": SHORT_S, "short": {}}
    short = short_config(cfg)
    for transport in TRANSPORTS:
        for (c, k), r in zip(runs, run_many(short, runs, transport, jobs)):
            out["short"][f"{c}/case{k}/{transport}"] = run_fingerprint(r)
    if full:
        out["table"] = {}
        for (c, k), r in zip(runs, run_many(cfg, runs, "bus", jobs)):
            out["table"][f"{c}/case{k}/bus"] = run_fingerprint(r)
    return out


def differences(stored: dict, now: dict, part: str) -> list[str]:
    """Human-readable differences of ``part`` (``short`` or ``table``)."""
    old, new = stored.get(part, {}), now.get(part, {})
    diffs = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if a is None or b is None:
            diffs.append(f"{key}: {'new' if a is None else 'missing'}")
            continue
        for field in ("rows", "columns", "commands_sha256", "signals_sha256"):
            if a[field] != b[field]:
                diffs.append(f"{key}: {field} differs")
        for m in sorted(set(a["metrics"]) | set(b["metrics"])):
            if a["metrics"].get(m) != b["metrics"].get(m):
                diffs.append(f"{key}: metrics.{m} {a['metrics'].get(m)} -> {b['metrics'].get(m)}")
    return diffs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--write", action="store_true", help=f"regenerate {STORE.relative_to(ROOT)}")
    ap.add_argument("--full", action="store_true", help="include the 12-run table of 20 s runs")
    ap.add_argument("--jobs", type=int, default=None)
    args = ap.parse_args(argv)
    now = compute(full=args.full, jobs=args.jobs)
    if args.write:
        if not args.full and STORE.exists():
            old = json.loads(STORE.read_text())
            if "table" in old:
                now["table"] = old["table"]  # keep the slow part unless it was recomputed
        STORE.write_text(json.dumps(now, indent=1, sort_keys=True) + "\n")
        print(f"wrote {STORE.relative_to(ROOT)} ({len(now['short'])} short runs"
              f"{', 12-run table' if 'table' in now else ''})")
        return 0
    stored = json.loads(STORE.read_text())
    diffs = differences(stored, now, "short") + (differences(stored, now, "table") if args.full else [])
    for d in diffs:
        print(d)
    print("fingerprint: " + ("DIFFERENT" if diffs else "identical")
          + f" ({len(now['short'])} short runs{', 12-run table' if args.full else ''})")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())

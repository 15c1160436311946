"""Lockstep and in-process real-time figures for BENCHMARKS.md (a plain script, not a test).

    python3 benchmarks/bench_lockstep.py [--seconds-rt 20]

1. Wall time of the full 12-run table (3 controllers x 4 cases, 20 s each)
   over the in-process bus, in one process and in two worker processes, and
   the same table direct (no bus) for comparison.
2. `arcnn-hil run` (both nodes in one process, real time, 1 kHz): sensor
   frame in -> command frame out latency p50/p99, period jitter, misses.
"""
from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time

from runtime.sim.runs import run_many
from runtime.config.tree import load_config
from runtime.sim.direct import CASES, CONTROLLERS


def table_wall(cfg, transport, jobs):
    runs = [(c, k) for k in CASES for c in CONTROLLERS]
    t0 = time.perf_counter()
    results = run_many(cfg, runs, transport, jobs)
    wall = time.perf_counter() - t0
    worst = {c: max(r.metrics["steady_max_error_m"] for r in results if r.controller == c) for c in CONTROLLERS}
    return wall, sum(r.wall_time_s for r in results), worst


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds-rt", type=float, default=20.0)
    args = ap.parse_args()
    cfg = load_config()
    print(f"# bench_lockstep  {time.strftime('%Y-%m-%d')}  Python {platform.python_version()}  "
          f"{platform.machine()}, 2-core VM\n")
    print("| table (12 runs x 20 s) | processes | wall s | sum of run times s |")
    print("|---|---:|---:|---:|")
    for transport, jobs in (("bus", 1), ("bus", 2), ("direct", 1), ("direct", 2)):
        wall, total, _ = table_wall(cfg, transport, jobs)
        print(f"| {transport} | {jobs} | {wall:.1f} | {total:.1f} |", flush=True)
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "run", "--duration-s", str(args.seconds_rt),
                           "--json"], capture_output=True, text=True)
    s = json.loads(proc.stdout)
    loop, lat = s["loop"], s["latency_in_out_us"]
    print(f"\n`arcnn-hil run --duration-s {args.seconds_rt:g}` (1 kHz, both nodes in one process, virtual bus):\n")
    print("| in->out p50 µs | in->out p99 µs | jitter p50/p99/p99.9/max µs | missed own / stall | "
          "frames lost | tracking max / RMS m |")
    print("|---:|---:|---|---|---:|---|")
    pj = loop["period_jitter_us"]
    print(f"| {lat['p50']} | {lat['p99']} | {pj['p50']}/{pj['p99']}/{pj['p99_9']}/{pj['max']} | "
          f"{loop['missed_own']} / {loop['missed_stall']} | {s['frames_lost']} | "
          f"{s['tracking_error_max_m']:.2e} / {s['tracking_error_rms_m']:.2e} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

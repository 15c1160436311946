"""Lockstep and in-process real-time figures for BENCHMARKS.md (a plain script, not a test).

    python3 benchmarks/bench_lockstep.py [--baseline main] [--virtual] [--seconds-rt 20] [--skip-rt] [--skip-wall]

1. CPU per cycle, bus path against direct path, in this one process: every
   run of the 12-run table (3 controllers x 4 cases, 20 s = 20 000 cycles)
   timed with ``time.process_time`` (set-up and metrics included), one after
   the other, the bus run right after its direct run.  Per controller and for
   the whole table.  ``--virtual`` adds the bus path on python-can's
   ``virtual`` (``bus.in_process_interface: virtual``) for comparison.
2. CPU time of the whole table over the bus, this tree against ``--baseline``
   (a git ref, checked out into a temporary worktree): ``arcnn-hil sim
   --controller all --case all --json`` in a subprocess each, user + system
   time of it and its worker processes (``RUSAGE_CHILDREN``), alternated,
   best of ``--repeats``.  The two JSON tables are compared (``wall_time_s``
   aside): the speed-up must not change a result.
3. Wall time of the table, bus and direct, in one and two processes.
4. `arcnn-hil run` (both nodes in one process, real time, 1 kHz): sensor
   frame in -> command frame out latency p50/p99, period jitter, misses.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from runtime.config.tree import load_config  # noqa: E402
from runtime.sim.direct import CASES, CONTROLLERS  # noqa: E402
from runtime.sim.runs import run_many, simulate  # noqa: E402


def table_wall(cfg, transport, jobs):
    runs = [(c, k) for k in CASES for c in CONTROLLERS]
    t0 = time.perf_counter()
    results = run_many(cfg, runs, transport, jobs)
    wall = time.perf_counter() - t0
    worst = {c: max(r.metrics["steady_max_error_m"] for r in results if r.controller == c) for c in CONTROLLERS}
    return wall, sum(r.wall_time_s for r in results), worst


def cpu_per_cycle(cfg, virtual: bool) -> None:
    cycles = int(round(cfg.sim.duration_s / cfg.loop.period_s))
    paths = [("direct", cfg, "direct"), ("bus", cfg, "bus")]
    if virtual:
        vcfg = dataclasses.replace(cfg, bus=dataclasses.replace(cfg.bus, in_process_interface="virtual"))
        paths.append(("bus (virtual)", vcfg, "bus"))
    cpu = {p[0]: {} for p in paths}
    simulate(cfg, "pid", 1, "bus")  # imports and first-call costs out of the figures
    for case in CASES:
        for name in CONTROLLERS:
            for label, c, transport in paths:
                t0 = time.process_time()
                simulate(c, name, case, transport)
                cpu[label][(name, case)] = time.process_time() - t0
    labels = [p[0] for p in paths]
    print(f"CPU per cycle (µs; {cycles} cycles a run, set-up and metrics included), one process:\n")
    print("| controller | " + " | ".join(labels) + " | bus / direct |" + (" virtual / direct |" if virtual else ""))
    print("|---|" + "---:|" * (len(labels) + 1 + virtual))
    rows = [(name, [(name, k) for k in CASES]) for name in CONTROLLERS] + [("12-run table", list(cpu["direct"]))]
    for title, keys in rows:
        per = {lab: sum(cpu[lab][k] for k in keys) / (len(keys) * cycles) * 1e6 for lab in labels}
        line = f"| {title} | " + " | ".join(f"{per[lab]:.1f}" for lab in labels)
        line += f" | {per['bus'] / per['direct']:.2f} |"
        if virtual:
            line += f" {per['bus (virtual)'] / per['direct']:.2f} |"
        print(line, flush=True)
    print(f"\ntable CPU: direct {sum(cpu['direct'].values()):.1f} s, bus {sum(cpu['bus'].values()):.1f} s"
          + (f", bus (virtual) {sum(cpu['bus (virtual)'].values()):.1f} s" if virtual else ""))


def _table_cpu(tree: Path, env_extra: dict) -> tuple[float, float, list]:
    env = dict(os.environ, **env_extra)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "sim", "--controller", "all", "--case", "all",
                           "--json"], cwd=tree, env=env, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    table = json.loads(proc.stdout)
    for m in table:
        m.pop("wall_time_s", None)
    return cpu, wall, table


def table_against_baseline(ref: str, repeats: int) -> None:
    rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", ref], capture_output=True,
                         text=True, check=True).stdout.strip()
    tmp = Path(tempfile.mkdtemp(prefix="bench-lockstep-"))
    base = tmp / "baseline"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base), ref], check=True,
                   capture_output=True)
    try:
        runs = {"baseline": [], "this tree": []}
        tables = {}
        for _ in range(repeats):
            for label, tree, env in (("baseline", base, {"PYTHONPATH": str(base)}),
                                     ("this tree", ROOT, {"PYTHONPATH": str(ROOT)})):
                cpu, wall, table = _table_cpu(tree, env)
                runs[label].append((cpu, wall))
                tables[label] = table
        print(f"\n12-run table over the bus (`arcnn-hil sim --controller all --case all --json`, 2 worker "
              f"processes), best of {repeats}, alternated:\n")
        print("| tree | CPU s (user + sys) | wall s |")
        print("|---|---:|---:|")
        best = {k: min(v) for k, v in runs.items()}
        print(f"| baseline {ref} ({rev}) | {best['baseline'][0]:.1f} | {best['baseline'][1]:.1f} |")
        print(f"| this tree | {best['this tree'][0]:.1f} | {best['this tree'][1]:.1f} |")
        print(f"\nCPU ratio this tree / baseline: {best['this tree'][0] / best['baseline'][0]:.2f}; results "
              + ("identical" if tables["baseline"] == tables["this tree"] else "DIFFERENT"))
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds-rt", type=float, default=20.0)
    ap.add_argument("--baseline", default="main", help="git ref to compare the table's CPU time with")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--virtual", action="store_true", help="also the bus path on python-can's virtual")
    ap.add_argument("--skip-wall", action="store_true")
    ap.add_argument("--skip-rt", action="store_true")
    args = ap.parse_args()
    cfg = load_config()
    print(f"# bench_lockstep  {time.strftime('%Y-%m-%d')}  Python {platform.python_version()}  "
          f"{platform.machine()}, {os.cpu_count()} CPUs\n")
    cpu_per_cycle(cfg, args.virtual)
    if not args.no_baseline:
        table_against_baseline(args.baseline, args.repeats)
    if not args.skip_wall:
        print("\n| table (12 runs x 20 s) | processes | wall s | sum of run times s |")
        print("|---|---:|---:|---:|")
        for transport, jobs in (("bus", 1), ("bus", 2), ("direct", 1), ("direct", 2)):
            wall, total, _ = table_wall(cfg, transport, jobs)
            print(f"| {transport} | {jobs} | {wall:.1f} | {total:.1f} |", flush=True)
    if args.skip_rt:
        return 0
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "run", "--duration-s", str(args.seconds_rt),
                           "--json"], capture_output=True, text=True, cwd=ROOT)
    s = json.loads(proc.stdout)
    loop, lat = s["loop"], s["latency_in_out_us"]
    print(f"\n`arcnn-hil run --duration-s {args.seconds_rt:g}` (1 kHz, both nodes in one process, "
          f"{cfg.bus.in_process_interface} bus):\n")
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

#!/usr/bin/env python3
"""Wall time of a 200-run Monte-Carlo sweep on the process pool and on a 2-worker Dask LocalCluster.

    python3 benchmarks/bench_sweep.py [--runs 200] [--duration-s 2] [--transport direct] [--workers 2]

The sweep: ARCNN on case 4, ``--runs`` plants drawn at random (mass, Coulomb
friction, bulk modulus), ``--duration-s`` each; on the pool also with the
controller's gains k1, k2, k3 drawn instead (a controller of its own every run).  The same spec runs on
:func:`runtime.sim.sweep.run_local` (``--workers`` processes) and on a
``distributed.LocalCluster(n_workers=--workers, threads_per_worker=1)`` on
127.0.0.1; the records are checked identical.  Per engine: wall time of the
sweep (the cluster's start-up reported apart), the sum of the runs' own wall
times, and the overhead per run ``(wall x workers - sum of run times) / runs``:
the worker time spent on anything but running (dispatch, pickling a
configuration, gathering, idle at the tail).
"""
from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from runtime.sim import sweep as sw  # noqa: E402


PLANTS = {
    "plant.mass_kg": {"distribution": "uniform", "low": 35.0, "high": 45.0},
    "plant.coulomb_friction_n": {"distribution": "normal", "mean": 10.0, "std": 2.0, "min": 0.0},
    "plant.bulk_modulus_pa": {"distribution": "log-uniform", "low": 1.5e8, "high": 3e8},
}
GAINS = {
    "controllers.arcnn.k1": {"distribution": "log-uniform", "low": 100.0, "high": 1000.0},
    "controllers.arcnn.k2": {"distribution": "log-uniform", "low": 50.0, "high": 500.0},
    "controllers.arcnn.k3": {"distribution": "log-uniform", "low": 10.0, "high": 1000.0},
}


def spec(runs: int, duration: float, transport: str, parameters=PLANTS):
    return sw.parse_spec({
        "controllers": ["arcnn"], "cases": [4], "transport": transport,
        "fixed": {"sim.duration_s": duration, "sim.steady_start_s": duration / 2},
        "bound": 1e-4,
        "monte_carlo": {"samples": runs, "seed": 1, "parameters": parameters},
    }, "bench_sweep")


def row(name, t, extra=""):
    print(f"| {name} | {t['workers']} | {t['wall_s']:.2f} | {t['run_time_sum_s']:.2f} | "
          f"{1e3 * t['wall_per_run_s']:.1f} | {1e3 * t['overhead_per_run_s']:.1f} | {extra} |", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--duration-s", type=float, default=2.0)
    ap.add_argument("--transport", default="direct", choices=("direct", "bus"))
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    s = spec(args.runs, args.duration_s, args.transport)
    print(f"# bench_sweep  {time.strftime('%Y-%m-%d')}  Python {platform.python_version()}  "
          f"{platform.machine()}\n")
    print(f"{args.runs} runs: ARCNN, case 4, {args.duration_s:g} s each over {args.transport}, "
          f"3 plant parameters drawn at random\n")
    print("| engine | workers | wall s | sum of run times s | wall per run ms | overhead per run ms | |")
    print("|---|---:|---:|---:|---:|---:|---|")
    pool = sw.sweep(s, jobs=args.workers)
    row("process pool", pool["timing"])
    # The controller's gains drawn instead: every run builds a controller of its own (its fused
    # step compiled with its gains, runtime.control.fuse), where the plant sweep builds one alike.
    gains = sw.sweep(spec(args.runs, args.duration_s, args.transport, GAINS), jobs=args.workers)
    row("process pool, k1, k2, k3 drawn instead", gains["timing"])
    try:
        import distributed
    except ImportError:
        print("| dask | — | — | — | — | — | not installed (pip install 'arcnn-hil[dask]') |")
        return 0
    t0 = time.perf_counter()
    with distributed.LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        start = time.perf_counter() - t0
        on_dask = sw.sweep(s, dask=client)
    same = all(on_dask[k] == pool[k] for k in ("spec", "runs", "summary"))
    row("dask LocalCluster", on_dask["timing"], f"cluster start-up {start:.2f} s; records "
        + ("identical" if same else "DIFFERENT"))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())

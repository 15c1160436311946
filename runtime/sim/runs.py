"""Closed-loop runs by transport, one or many (worker processes for many)."""
from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

from runtime.sim.direct import RunResult, simulate_direct


def simulate(cfg, controller_name: str, case: int, transport: str | None = None) -> RunResult:
    """One closed-loop run of ``cfg.sim.duration_s``; ``transport`` (``bus`` or ``direct``)
    defaults to ``cfg.sim.transport``."""
    transport = transport or cfg.sim.transport
    if transport == "direct":
        return simulate_direct(cfg, controller_name, case)
    from runtime.sim.lockstep import simulate_over_bus  # python-can: only when a bus is used

    return simulate_over_bus(cfg, controller_name, case)


def _run_one(job):
    cfg, name, case, transport = job
    return simulate(cfg, name, case, transport=transport)


def run_many(cfg, runs, transport: str, jobs: int | None):
    """Independent runs, in worker processes when there is more than one core to use."""
    jobs = jobs or min(len(runs), os.cpu_count() or 1)
    wall0 = time.perf_counter()
    work = [(cfg, name, case, transport) for name, case in runs]
    if jobs <= 1 or len(runs) == 1:
        results = [_run_one(w) for w in work]
    else:
        with ProcessPoolExecutor(jobs) as pool:
            results = list(pool.map(_run_one, work))
    print(f"  {len(runs)} run(s) over {transport} in {time.perf_counter() - wall0:.2f} s wall "
          f"({jobs} process(es))", file=sys.stderr)
    return results

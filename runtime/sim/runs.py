"""Closed-loop runs by transport, one or many (worker processes for many)."""
from __future__ import annotations

import os
import sys
import time

from runtime.errors import ConfigError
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


def run_many(cfg, runs, transport: str, jobs: int | None, progress=None):
    """Independent runs, in worker processes when there is more than one core to use.

    ``progress(done, total)`` is called after each run (runtime.sim.progress).
    """
    jobs = jobs or min(len(runs), os.cpu_count() or 1)
    wall0 = time.perf_counter()
    work = [(cfg, name, case, transport) for name, case in runs]
    tick = progress or (lambda done, total: None)
    results = []
    if jobs <= 1 or len(runs) == 1:
        for w in work:  # Ctrl-C: KeyboardInterrupt at once
            results.append(_run_one(w))
            tick(len(results), len(work))
    else:
        results = _run_in_pool(work, jobs, tick)
    print(f"  {len(runs)} run(s) over {transport} in {time.perf_counter() - wall0:.2f} s wall "
          f"({jobs} process(es))", file=sys.stderr)
    return results


def _run_in_pool(work, jobs: int, tick=lambda done, total: None):
    """The runs in ``jobs`` worker processes; on SIGINT (or any error) the workers are killed, not awaited.

    ``concurrent.futures.ProcessPoolExecutor`` waits for the running runs
    on the way out of its ``with`` (seconds to minutes after Ctrl-C);
    ``multiprocessing.Pool.terminate`` ends them at once.
    """
    import multiprocessing

    from runtime.sim.workers import worker_init

    pool = multiprocessing.get_context().Pool(jobs, initializer=worker_init, initargs=(os.getpid(),))
    try:
        outcomes = []
        for outcome in pool.imap(_run_one_in_worker, work, chunksize=1):  # an interruptible wait, in order
            outcomes.append(outcome)
            tick(len(outcomes), len(work))
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()
    results = []
    for ok, value in outcomes:
        if not ok:
            kind, *rest = value
            if kind == "config":
                raise ConfigError(*rest)
            raise RuntimeError(f"a run failed in a worker process: {rest[0]}\n{rest[1]}")
        results.append(value)
    return results


def _run_one_in_worker(job):
    """``(True, result)`` or ``(False, what went wrong)`` in plain data.

    The pool must get every outcome back: an exception that does not
    unpickle in the parent (ConfigError's two-argument constructor does not)
    kills the pool's result thread, and the parent would wait for ever.
    """
    try:
        return True, _run_one(job)
    except ConfigError as exc:
        return False, ("config", exc.key_path, exc.message)
    except Exception as exc:  # noqa: BLE001 - handed to the parent, which raises it
        import traceback

        return False, ("error", f"{type(exc).__name__}: {exc}", traceback.format_exc())

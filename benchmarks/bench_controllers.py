#!/usr/bin/env python3
"""Per-step cost of the controllers (PID, ARC, ARCNN) on this machine.

    python3 benchmarks/bench_controllers.py [--steps 20000] [--repeats 5] [--no-wall] [--json]
    python3 benchmarks/bench_controllers.py --parts
    python3 benchmarks/bench_controllers.py --baseline REV [--rounds 3]

For the rig configuration (configs/emulated-rig.yaml) and the paper's
(configs/paper.yaml), each controller is built by
:func:`runtime.control.registry.make_controller` and fed a realistic measurement sequence:
the position, velocity and pressures recorded by a short direct simulation of
that controller on case 1 (:func:`runtime.sim.runs.simulate`), replayed into a
fresh controller (``reset`` at the first sample, as the loop does).  Every
``step`` is timed on its own with ``time.perf_counter_ns``; the median cost
of an identically timed empty call is subtracted.  A repetition gives a
median and a p99; the table shows the median over ``--repeats`` repetitions
of each.  Numbers are in µs.

Last, the wall time of the 12-run table (``arcnn-hil sim --direct``: three
controllers × four cases on the rig configuration), run in-process and
sequentially.

``--parts``: where the rig ARCNN and ARC steps go.  The bytecode a step runs
(an opcode trace over 100 steps after 500 of warm-up: instructions, and the
float operations among them, ``BINARY_OP``), and the parts of the step timed
on their own (``timeit``, best of 7, with the state of step 2000): the
network kernel, the two least squares, the rest of the estimator update
(filters, spool twin, g3), the reference, the observer's prediction, and
what is left of the step's median (the law and its bookkeeping).  Last, the
floor: a generated straight-line function with as many ``BINARY_OP`` as the
step runs and the same calls into ``math`` (counted by a profile hook), with
one operand load per operation and nothing else, timed like a step.  No
rewrite of the step that keeps its results to the bit does fewer of those
operations, so no such rewrite runs faster than the floor on this machine.

``--baseline REV``: this tree against the controllers of git revision
``REV`` (a temporary worktree), the two runs of this script (``--no-wall``)
alternated ``--rounds`` times in one sitting, so that a host whose speed
drifts (this VM's does, by 10 % within an hour) moves both alike.  Prints
each row's medians, round by round, their median and the ratio this tree /
baseline.  Rows whose code did not change (the paper's configuration) show
what the drift alone does.
"""
from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from runtime.config.tree import CONFIG_DIR, load_config  # noqa: E402
from runtime.control.registry import make_controller  # noqa: E402
from runtime.sim.direct import CASES, CONTROLLERS  # noqa: E402
from runtime.sim.runs import simulate  # noqa: E402

CONFIGS = ("emulated-rig", "paper")


def measurements(cfg, name: str, steps: int):
    """``steps`` samples ``(t, x1, x2, p1, p2)`` recorded by a direct case-1 run of ``name``."""
    duration = steps * cfg.loop.period_s
    sim = dataclasses.replace(cfg.sim, duration_s=duration, steady_start_s=min(cfg.sim.steady_start_s, duration / 2))
    r = simulate(dataclasses.replace(cfg, sim=sim), name, 1, transport="direct")
    cols = [r.column(c).tolist() for c in ("t", "position_m", "velocity_m_s", "p1_pa", "p2_pa")]
    return list(zip(*cols))


def _empty(t, x1, x2, p1, p2):
    return 0.0


def time_steps(step, samples) -> list[int]:
    """Nanoseconds of each ``step(*sample)`` call, timed one by one."""
    clock = time.perf_counter_ns
    out = [0] * len(samples)
    i = 0
    for t, x1, x2, p1, p2 in samples:
        t0 = clock()
        step(t, x1, x2, p1, p2)
        out[i] = clock() - t0
        i += 1
    return out


def percentile(sorted_values, q: float) -> float:
    k = min(len(sorted_values) - 1, int(round(q * (len(sorted_values) - 1))))
    return sorted_values[k]


def bench(cfg, name: str, samples, repeats: int) -> dict:
    medians, p99s = [], []
    for _ in range(repeats):
        ctrl = make_controller(cfg, name)
        ctrl.reset(samples[0][0], samples[0][1])
        gc.collect()
        gc.disable()
        try:
            overhead = statistics.median(time_steps(_empty, samples))
            ns = sorted(time_steps(ctrl.step, samples))
        finally:
            gc.enable()
        medians.append((statistics.median(ns) - overhead) / 1000.0)
        p99s.append((percentile(ns, 0.99) - overhead) / 1000.0)
    return {"median_us": statistics.median(medians), "p99_us": statistics.median(p99s),
            "median_spread_us": (min(medians), max(medians))}


def wall_time_12(cfg) -> float:
    t0 = time.perf_counter()
    for case in CASES:
        for name in CONTROLLERS:
            simulate(cfg, name, case, transport="direct")
    return time.perf_counter() - t0


def warmed(cfg, name: str, warm: int, more: int):
    """A controller that has stepped through ``warm`` recorded samples, and the ``more`` that follow."""
    samples = measurements(cfg, name, warm + more)
    c = make_controller(cfg, name)
    c.reset(samples[0][0], samples[0][1])
    for smp in samples[:warm]:
        c.step(*smp)
    return c, samples[warm:]


def _steps_hooked(cfg, name: str, set_hook, hook, warm: int, traced: int) -> None:
    """``traced`` steps of a warmed controller with ``set_hook(hook)`` (sys.settrace / sys.setprofile) on."""
    c, samples = warmed(cfg, name, warm, traced)
    set_hook(hook)
    try:
        for smp in samples:
            c.step(*smp)
    finally:
        set_hook(None)


def bytecode_per_step(cfg, name: str, warm: int = 500, traced: int = 100) -> tuple[float, float]:
    """``(instructions, BINARY_OP instructions)`` a step, from an opcode trace."""
    import dis

    binary_op = dis.opmap["BINARY_OP"]
    counts = [0, 0]

    def opcode(frame, event, arg):
        if event == "opcode":
            counts[0] += 1
            if frame.f_code.co_code[frame.f_lasti] == binary_op:
                counts[1] += 1
        return opcode

    def call(frame, event, arg):
        frame.f_trace_opcodes = True
        frame.f_trace_lines = False
        return opcode

    _steps_hooked(cfg, name, sys.settrace, call, warm, traced)
    return counts[0] / traced, counts[1] / traced


def math_calls_per_step(cfg, name: str, warm: int = 500, traced: int = 100) -> dict[str, float]:
    """Calls into the ``math`` module a step makes, by function name, from a profile hook."""
    import math

    counts: dict[str, int] = {}

    def profile(frame, event, arg):
        if event == "c_call" and getattr(math, getattr(arg, "__name__", ""), None) is arg:
            counts[arg.__name__] = counts.get(arg.__name__, 0) + 1

    _steps_hooked(cfg, name, sys.setprofile, profile, warm, traced)
    return {k: v / traced for k, v in sorted(counts.items())}


def floor_program(binary_ops: int, calls: dict[str, int]):
    """``floor(v, a, b, _, _)``: ``binary_ops`` float operations in chains of eight
    (``((v*a)+b)*a…``, one operand load each) and ``calls[name]`` calls of each
    ``math`` function, straight-line on locals; the values stay near 1."""
    import math

    lines = ["def floor(v, a, b, _p1, _p2):"]  # a step's five arguments
    left = binary_ops
    while left > 0:
        expr = "v"
        for i in range(min(8, left)):
            expr = f"({expr} * a)" if i % 2 == 0 else f"({expr} + b)"
        lines.append(f"    v = {expr}")
        left -= min(8, left)
    ns: dict = {}
    for fn, count in calls.items():
        ns["_" + fn] = getattr(math, fn)
        lines += [f"    w = _{fn}(a)"] * count
    lines.append("    return v")
    exec(compile("\n".join(lines) + "\n", "<floor>", "exec"), ns)
    return ns["floor"]


def floor_us(binary_ops: int, calls: dict[str, float], repeats: int = 5) -> float:
    """Median µs of :func:`floor_program`, timed as :func:`bench` times a step."""
    fn = floor_program(binary_ops, {k: int(round(v)) for k, v in calls.items()})
    samples = [(0.5, 0.999, 0.001, 0.0, 0.0)] * 20000
    medians = []
    for _ in range(repeats):
        gc.collect()
        gc.disable()
        try:
            overhead = statistics.median(time_steps(_empty, samples))
            ns = time_steps(fn, samples)
        finally:
            gc.enable()
        medians.append((statistics.median(ns) - overhead) / 1000.0)
    return statistics.median(medians)


def step_parts(cfg, name: str) -> dict[str, float]:
    """µs of each part of the rig step, timed on its own (see the module doc)."""
    import timeit

    def best(fn, n=20000):
        return min(timeit.repeat(fn, number=n, repeat=7)) / n * 1e6

    c, samples = warmed(cfg, name, 2000, 1000)
    t, x1, x2, p1, p2 = samples[0]
    est, w = c.estimator, c.w_hat
    parts = {}
    if c.net is not None:
        parts["network kernel"] = best(lambda: est._network_update(x1, x2, 3.0, 0.01, w))
    parts["force least squares (4)"] = best(lambda: est.force.update4(0.1, 0.2, 0.3, 1.0, 0.5))
    parts["flow least squares (2)"] = best(lambda: est.flow.update2(0.1, 0.2, 0.5))
    update = best(lambda: est.update(x1, x2, 1000.0, 0.3, 1.0, 2.0, p1, p2, 1e-3, 1e-3, w))
    parts["estimator filters, spool twin, g3"] = update - sum(parts.values())
    parts["reference"] = best(lambda: c.reference.eval(t))
    parts["observer prediction"] = best(lambda: c._predict_pressures(40.0, 1e-12, 1.0, 0.0, 0.0))
    median = bench(cfg, name, measurements(cfg, name, 10000), 5)["median_us"]
    parts["law and bookkeeping (the rest)"] = median - sum(parts.values())
    parts["step median"] = median
    return parts


def print_parts() -> None:
    cfg = load_config(CONFIG_DIR / "emulated-rig.yaml")
    for name in ("arcnn", "arc"):
        parts = step_parts(cfg, name)  # timed before any tracing
        ops, fops = bytecode_per_step(cfg, name)
        calls = math_calls_per_step(cfg, name)
        said = ", ".join(f"{v:g} {k}" for k, v in calls.items())
        print(f"{name} (emulated-rig): {ops:.0f} bytecode instructions a step, {fops:.0f} of them float "
              f"operations (BINARY_OP); math calls: {said}\n")
        print("| part | µs |\n|---|---:|")
        for k, v in parts.items():
            print(f"| {k} | {v:.2f} |")
        print(f"| floor: {fops:.0f} BINARY_OP and the same math calls, straight-line, nothing else "
              f"| {floor_us(int(round(fops)), calls):.2f} |")
        print()


def against_baseline(ref: str, rounds: int, steps: int, repeats: int) -> int:
    """``--baseline`` (see the module doc)."""
    root = Path(__file__).resolve().parent.parent
    rev = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", ref], capture_output=True, text=True,
                         check=True).stdout.strip()
    tmp = Path(tempfile.mkdtemp(prefix="bench-controllers-"))
    base = tmp / "baseline"
    subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(base), ref], check=True,
                   capture_output=True)
    medians: dict[str, dict[tuple[str, str], list[float]]] = {"baseline": {}, "this tree": {}}
    try:
        for _ in range(rounds):
            for label, tree in (("baseline", base), ("this tree", root)):
                out = subprocess.run([sys.executable, str(tree / "benchmarks" / "bench_controllers.py"), "--no-wall",
                                      "--json", "--steps", str(steps), "--repeats", str(repeats)],
                                     capture_output=True, text=True, check=True, cwd=tree,
                                     env={**__import__("os").environ, "PYTHONPATH": str(tree)}).stdout
                for r in json.loads(out)["rows"]:
                    medians[label].setdefault((r["controller"], r["config"]), []).append(r["median_us"])
    finally:
        subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(base)], capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"Python {platform.python_version()} on {platform.machine()}; step median µs, {rounds} rounds "
          f"alternated (baseline {ref} = {rev}, then this tree)\n")
    print("| controller | config | baseline, by round | this tree, by round | baseline | this tree | ratio |")
    print("|---|---|---|---|---:|---:|---:|")
    for key, b in medians["baseline"].items():
        t = medians["this tree"].get(key)
        if not t:
            continue
        mb, mt = statistics.median(b), statistics.median(t)
        print(f"| {key[0]} | {key[1]} | {' / '.join(f'{x:.2f}' for x in b)} | {' / '.join(f'{x:.2f}' for x in t)} "
              f"| {mb:.2f} | {mt:.2f} | {mt / mb:.2f} |")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-wall", action="store_true", help="skip the 12-run wall time")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--parts", action="store_true", help="only: where the rig ARCNN/ARC step goes")
    ap.add_argument("--baseline", metavar="REV", help="only: this tree against REV's controllers, alternated")
    ap.add_argument("--rounds", type=int, default=3, help="with --baseline: alternations (default 3)")
    args = ap.parse_args(argv)
    if args.baseline:
        return against_baseline(args.baseline, args.rounds, args.steps, args.repeats)
    if args.parts:
        print_parts()
        return 0

    rows = []
    for cname in CONFIGS:
        cfg = load_config(CONFIG_DIR / f"{cname}.yaml")
        for name in CONTROLLERS:
            samples = measurements(cfg, name, args.steps)
            r = bench(cfg, name, samples, args.repeats)
            rows.append({"controller": name, "config": cname, "steps": len(samples), **r})
    wall = None if args.no_wall else wall_time_12(load_config(CONFIG_DIR / "emulated-rig.yaml"))

    if args.json:
        print(json.dumps({"python": platform.python_version(), "rows": rows, "wall_12_runs_s": wall}, indent=2))
        return 0
    print(f"Python {platform.python_version()} on {platform.machine()}; "
          f"{args.steps} steps, median of {args.repeats} repetitions; µs per step, timer overhead subtracted\n")
    print("| controller | config | median µs | p99 µs |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {r['controller']} | {r['config']} | {r['median_us']:.2f} | {r['p99_us']:.2f} |")
    if wall is not None:
        print(f"\n12-run table (rig config, direct, sequential, in-process): {wall:.2f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

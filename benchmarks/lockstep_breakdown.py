"""Where a lockstep cycle's CPU goes, by part, from a statistical profile (a plain script, not a test).

    python3 benchmarks/lockstep_breakdown.py [--controller pid] [--case 4] [--runs 15]
    python3 benchmarks/lockstep_breakdown.py --step-time [--controller C] | --interference | --split

Runs ``arcnn-hil sim`` over the bus (20 s, 20 000 cycles) ``--runs`` times
in this process with a ``SIGPROF`` interval timer (0.5 ms of CPU) and files
every sample under the innermost stack frame that belongs to a part of the
cycle: the plant model, the sensor model, the controller step and the signal
record (all four are in the direct path too), and the bus path's own parts --
sending the cycle's four frames (encode with CRC, CanLink, one Message per
receiver), receiving them (queue, filters, E2E check, decode, port), the
controller node's and the emulator node's own logic, the harness loop.
Prints CPU per cycle (``time.process_time``) and a Markdown table of the
parts' shares and µs per cycle.

Read it as a profile, not a stopwatch: CPython runs a signal handler at its
next check point (a function entry, a loop's back-edge, after a C call), so a
few hundred nanoseconds at a time are filed under the code that runs next;
the parts are coarse enough for that not to matter much.  Code shared with
the direct path runs slower here than there (more code and data per cycle):
compare its rows with ``--direct``.

``--step-time``: how much slower, and why.  The controller step
(``ControlSide.step``) timed in place with ``time.perf_counter_ns``, in a
direct run and in a bus run of the same controller and case (median µs a
step, the timer's own cost included in both); then the inputs each run gave
the step, replayed into a fresh controller in a loop of nothing else.  The
same code on the same inputs: what differs is what runs between two steps.

``--interference``: what in a bus cycle slows the step.  A direct ARCNN loop
(case 4) with the step timed in place, and between two steps one of: nothing;
a tight loop; direct PID cycles of another plant (1 and 3 of them); a PID
lockstep cycle on :class:`drivers.link.FakeLink` (no python-can); a PID
lockstep cycle on the bus.  For each: the instructions it runs and how many
distinct ones (code object and offset) there are among them, from an opcode
trace, and the step's median in each sitting.

``--split``: the bus path's CPU a cycle split into its own work and the
slowdown of the work it shares with the direct path.  The shared calls (the
controller step, the plant model's advance and the sensor sample, the signal
row) are timed in place with ``time.perf_counter_ns`` in a direct and a bus
run of each controller (case 4); with the runs' CPU a cycle
(``time.process_time``, the timers included in both): bus-only work = bus
CPU - shared in the bus run; slowdown = shared in the bus run - shared in
the direct run; and the ratio the bus path would have if the shared work ran
as fast beside it as it does alone, (direct + bus-only) / direct.
"""
from __future__ import annotations

import argparse
import collections
import signal
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from runtime.config.tree import load_config  # noqa: E402
from runtime.sim.runs import simulate  # noqa: E402

CONTROL = {"control_side.py", "pid.py", "indirect.py", "estimation.py", "network.py", "arcnn.py",
           "trajectories.py", "shaping.py", "velocity.py", "valve.py", "base.py", "registry.py", "model.py"}


def part(code) -> str | None:
    """The part of the cycle a code object belongs to, or None (look further out)."""
    fn, name = code.co_filename, code.co_name
    base = fn.rsplit("/", 1)[-1]
    folder = fn.rsplit("/", 2)[-2] if fn.count("/") >= 2 else ""
    if "RK4" in fn or (folder == "plant_emulator" and base == "model.py") or (base == "side.py" and name == "advance"):
        return "plant model (RK4)"
    if base == "sensors.py" or (base == "side.py" and name == "sample"):
        return "sensor model"
    if folder == "control" and base in CONTROL or base == "control_side.py":
        return "controller step"
    if base == "direct.py" and name == "record":
        return "signal record"
    if base in ("metrics.py", "layout.py", "dbc.py", "codegen.py") or "yaml" in fn or name == "finish" \
            or (base == "lockstep.py" and name == "__init__"):
        return "set-up and metrics"
    if fn.startswith("<sender") or name in ("_send_inproc", "send_data"):
        return "bus: send 4 frames (encode + CRC, CanLink, a Message per receiver)"
    if fn.startswith(("<e2e check", "<codec", "<SensorInput", "<CommandInput")) \
            or name in ("_drain_inproc", "_recv_inproc", "_recv_skipping") or (base == "e2e.py" and name == "check"):
        return "bus: receive 4 frames (queue, filters, E2E check, decode, port)"
    if base == "node.py" and folder == "plant_emulator":
        return "bus: emulator node logic (SYNC, sample, valve timer)"
    if base in ("controller_node.py", "supervisor.py", "frames.py"):
        return "bus: controller node logic (gather, supervisor, windows)"
    if base == "lockstep.py":
        return "bus: harness loop"
    if base == "direct.py":
        return "direct: harness loop"
    return None


def step_time(controller: str, case: int) -> int:
    """``--step-time`` (see the module doc)."""
    import statistics

    from runtime.node.control_side import ControlSide

    cfg = load_config()
    clock = time.perf_counter_ns
    plain = ControlSide.step
    inputs: list = []
    ns: list = []

    def timed(self, t, y, v, p1, p2):
        inputs.append((t, y, v, p1, p2))
        t0 = clock()
        u = plain(self, t, y, v, p1, p2)
        ns.append(clock() - t0)
        return u

    print(f"{controller}, case {case}: controller step, median µs (the timer included)\n")
    print("| path | in place | its inputs replayed alone |")
    print("|---|---:|---:|")
    simulate(cfg, controller, case, "bus")  # imports and first-call costs out of the figures
    for transport in ("direct", "bus"):
        inputs.clear()
        ns.clear()
        ControlSide.step = timed
        try:
            simulate(cfg, controller, case, transport)
        finally:
            ControlSide.step = plain
        in_place = statistics.median(ns) / 1000.0
        side = ControlSide(cfg, controller)
        side.reset(inputs[0][0], inputs[0][1])
        alone = [0] * len(inputs)
        step = side.step
        for i, smp in enumerate(inputs):
            t0 = clock()
            step(*smp)
            alone[i] = clock() - t0
        print(f"| {transport} | {in_place:.2f} | {statistics.median(alone) / 1000.0:.2f} |")
    return 0


def _instructions(fn, calls: int = 50) -> tuple[float, int]:
    """``(instructions a call, distinct instructions)`` of ``fn()``, from an opcode trace of ``calls`` calls."""
    executed = 0
    distinct: set = set()

    def opcode(frame, event, arg):
        nonlocal executed
        if event == "opcode":
            executed += 1
            distinct.add((frame.f_code, frame.f_lasti))
        return opcode

    def call(frame, event, arg):
        frame.f_trace_opcodes = True
        return opcode

    sys.settrace(call)
    try:
        for _ in range(calls):
            fn()
    finally:
        sys.settrace(None)
    return executed / calls, len(distinct)


def interference(repeats: int = 2, steps: int = 8000) -> int:
    """``--interference`` (see the module doc)."""
    import statistics

    from plant_emulator.side import PlantSide
    from runtime.node.control_side import ControlSide
    from runtime.sim.lockstep import LockstepRig

    cfg = load_config()
    ts = cfg.loop.period_s

    def tight(n=600):
        s = 0.0
        for i in range(n):
            s += i * 0.5
        return s

    other_plant = PlantSide(cfg, 2)
    other_ctrl = ControlSide(cfg, "pid")
    other_ctrl.reset(0.0, other_plant.sample()[0])

    def pid_direct():
        other_plant.advance(other_ctrl.step(0.0, *other_plant.sample()))

    def pid_direct3():
        pid_direct()
        pid_direct()
        pid_direct()

    fake = LockstepRig(cfg, "pid", 4, fake_links=True)
    bus = LockstepRig(cfg, "pid", 4)
    between = [("nothing", lambda: None), ("a tight loop (600 iterations)", tight),
               ("a direct PID cycle", pid_direct), ("3 direct PID cycles", pid_direct3),
               ("a PID lockstep cycle on FakeLinks", fake.step), ("a PID lockstep cycle on the bus", bus.step)]
    for _ in range(500):  # warm: specialised bytecode, the rigs past their start
        for _, fn in between:
            fn()
    counts = {label: _instructions(fn) for label, fn in between}
    medians: dict = {label: [] for label, _ in between}
    clock = time.perf_counter_ns
    for _ in range(repeats):
        for label, fn in between:
            plant = PlantSide(cfg, 4)
            ctrl = ControlSide(cfg, "arcnn")
            ctrl.reset(0.0, plant.sample()[0])
            step, sample, advance = ctrl.step, plant.sample, plant.advance
            ns = [0] * steps
            held = 0.0
            for k in range(steps):
                s = sample()
                t0 = clock()
                u = step(k * ts, *s)
                ns[k] = clock() - t0
                advance(held)  # the rig's one cycle of command delay
                held = u
                fn()
            medians[label].append(statistics.median(ns[1000:]) / 1000.0)
    fake.close()
    bus.close()
    print("arcnn, case 4, direct: the step timed in place (median µs, the timer included), with something "
          f"run between two steps; {repeats} sittings, the rows alternated\n")
    print("| between two steps | instructions | distinct instructions | step median µs |")
    print("|---|---:|---:|---|")
    for label, _ in between:
        n, d = counts[label]
        print(f"| {label} | {n:.0f} | {d} | " + " / ".join(f"{m:.2f}" for m in medians[label]) + " |")
    return 0


def split(controllers=("arcnn", "arc", "pid"), case: int = 4, runs: int = 3) -> int:
    """``--split`` (see the module doc)."""
    from plant_emulator.side import PlantSide
    from runtime.node.control_side import ControlSide
    from runtime.sim.direct import Recorder

    cfg = load_config()
    cycles = int(round(cfg.sim.duration_s / cfg.loop.period_s))
    clock = time.perf_counter_ns
    spent = [0]
    wrapped = [(ControlSide, "step"), (PlantSide, "advance"), (PlantSide, "sample"), (Recorder, "record")]
    plain = {(cls, name): getattr(cls, name) for cls, name in wrapped}

    def timed(fn):
        def call(*args):
            t0 = clock()
            r = fn(*args)
            spent[0] += clock() - t0
            return r
        return call

    simulate(cfg, "pid", 1, "bus")  # imports and first-call costs out of the figures
    print(f"case {case}, {runs} runs of {cycles} cycles each per path, µs a cycle (means; the timers' "
          "own cost included in both paths)\n")
    print("| controller | direct CPU | bus CPU | shared, direct | shared, bus | bus-only work | "
          "slowdown of the shared work | bus / direct | (direct + bus-only) / direct |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name in controllers:
        cpu, shared = {}, {}
        for transport in ("direct", "bus"):
            total_cpu = total_shared = 0.0
            for _ in range(runs):
                spent[0] = 0
                for cls, attr in wrapped:
                    setattr(cls, attr, timed(plain[(cls, attr)]))
                try:
                    t0 = time.process_time()
                    simulate(cfg, name, case, transport)
                    total_cpu += time.process_time() - t0
                finally:
                    for cls, attr in wrapped:
                        setattr(cls, attr, plain[(cls, attr)])
                total_shared += spent[0] * 1e-9
            cpu[transport] = total_cpu / (runs * cycles) * 1e6
            shared[transport] = total_shared / (runs * cycles) * 1e6
        own = cpu["bus"] - shared["bus"]
        slow = shared["bus"] - shared["direct"]
        print(f"| {name} | {cpu['direct']:.1f} | {cpu['bus']:.1f} | {shared['direct']:.1f} | {shared['bus']:.1f} | "
              f"{own:.1f} | {slow:.1f} | {cpu['bus'] / cpu['direct']:.2f} | "
              f"{(cpu['direct'] + own) / cpu['direct']:.2f} |", flush=True)
    return 0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--controller", default="pid")
    ap.add_argument("--case", type=int, default=4)
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--direct", action="store_true", help="profile the direct path instead")
    ap.add_argument("--step-time", action="store_true",
                    help="only: the controller step timed in place, direct against bus, and replayed alone")
    ap.add_argument("--interference", action="store_true",
                    help="only: the step's slowdown against what runs between two steps")
    ap.add_argument("--split", action="store_true",
                    help="only: the bus path's own work and the slowdown of the shared work, per controller")
    args = ap.parse_args()
    if args.split:
        return split()
    if args.interference:
        return interference()
    if args.step_time:
        return step_time(args.controller, args.case)
    cfg = load_config()
    transport = "direct" if args.direct else "bus"
    simulate(cfg, args.controller, args.case, transport)  # imports and first-call costs out of the figures
    counts: collections.Counter = collections.Counter()

    def on_sample(signum, frame):
        f = frame
        while f is not None:
            p = part(f.f_code)
            if p:
                counts[p] += 1
                return
            f = f.f_back
        counts["other"] += 1

    signal.signal(signal.SIGPROF, on_sample)
    signal.setitimer(signal.ITIMER_PROF, 0.0005, 0.0005)
    t0 = time.process_time()
    for _ in range(args.runs):
        simulate(cfg, args.controller, args.case, transport)
    cpu = time.process_time() - t0
    signal.setitimer(signal.ITIMER_PROF, 0, 0)
    cycles = int(round(cfg.sim.duration_s / cfg.loop.period_s)) * args.runs
    per = cpu / cycles * 1e6
    total = sum(counts.values())
    print(f"{args.controller}, case {args.case}, {transport}: {per:.1f} µs CPU a cycle "
          f"({args.runs} runs, {total} samples; the profiler's handler included)\n")
    print("| part | share | µs a cycle |")
    print("|---|---:|---:|")
    for name, n in counts.most_common():
        print(f"| {name} | {100 * n / total:.1f} % | {per * n / total:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

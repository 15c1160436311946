#!/usr/bin/env python3
"""What recording costs the loop: per-cycle loop-path work, and `arcnn-hil run` with and without a record.

    python3 benchmarks/bench_record_loop.py [--seconds 10] [--pairs 3] [--set KEY=VALUE] [--json]
    python3 benchmarks/bench_record_loop.py --sizes

Part 1, loop path (timeit, median of repeats, in this process): the work the
loop thread does per cycle for the record -- ``CycleRecorder.put`` (the row:
reference derivatives, controller signals, truth; one ``SignalWriter.put``),
``LoopRecording.before_cycle`` and, per frame, the CAN tap's
``CanRecorder.put`` (a cycle has 4 frames plus a status frame every 100th).

Part 2, end to end: ``arcnn-hil run --duration-s N --json`` (both nodes in
one process, 1 kHz, the rig's real-time set-up), alternately with
``--record DIR`` and ``--no-record``, ``--pairs`` times each, so both see
the same machine weather.  From each run's summary: the loop thread's
compute time per cycle (wake -> end of cycle: node cycle, the row, the
pacer's bookkeeping) p50/p99/p99.9, period jitter p99, own overruns,
and the process's CPU per cycle from ``getrusage`` (loop thread, writer
threads and housekeeping together: the whole cost of recording).
Medians over the pairs are printed as a Markdown table.

``--sizes``: the 12 runs of ``sim --out`` against the ``%.9g`` CSV the same
runs wrote before run records (runtime.sim.report.write_signals); with
``--set`` both are of the configuration so changed.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import timeit
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def loop_path(tmp: Path, number: int = 20000, repeat: int = 5) -> dict:
    from drivers.canlog import CanRecorder
    from runtime.config.tree import load_config
    from runtime.node.recorder import CycleRecorder, emulator_truth, record_columns
    from runtime.rt.recording import LoopRecording
    from runtime.sim.lockstep import LockstepRig

    cfg = load_config()
    cfg = dataclasses.replace(cfg, record=dataclasses.replace(cfg.record, signal_queue_rows=1 << 17,
                                                               can_queue_frames=1 << 17))
    out = {}
    with LockstepRig(cfg, "arcnn", 1) as rig:
        for _ in range(500):  # armed, adapting, the reference moving
            rig.step()
        cols, dtypes = record_columns(rig.control.controller, loop=True, truth=True)
        rec = LoopRecording(cfg, tmp, "run", cols, dtypes, None, name="bench")
        cyc = CycleRecorder(rig.node, rec, loop=True, truth=emulator_truth(rig.emulator))
        k, t_ns = rig.k, rig.clock.t_ns

        def put_row():
            cyc.put(k, t_ns, True, 0, 1000, 120_000, 80_000)

        def ring_reset():
            w = rec.active.signals
            w._tail = w._head  # an empty ring each repeat: put, never drop (no writer running meanwhile)

        times = []
        for _ in range(repeat):
            ring_reset()
            times.append(timeit.timeit(put_row, number=min(number, 1 << 16)) / min(number, 1 << 16))
        out["row_put_us"] = statistics.median(times) * 1e6
        out["row_build_us"] = statistics.median(timeit.repeat(lambda: cyc.row(k, t_ns, True, 0, 1000, 120_000, 80_000),
                                                               number=number, repeat=repeat)) / number * 1e6
        sup = rig.supervisor
        out["before_cycle_us"] = statistics.median(timeit.repeat(lambda: rec.before_cycle(sup), number=number,
                                                                 repeat=repeat)) / number * 1e6
        rec.close({})
        can = CanRecorder(tmp / "b.blf", start=False, capacity=1 << 17)
        data = bytes(8)

        def put_frame():
            can.put(t_ns, 0x181, data, True)

        times = []
        for _ in range(repeat):
            can._tail = can._head
            times.append(timeit.timeit(put_frame, number=min(number, 1 << 16)) / min(number, 1 << 16))
        out["frame_put_us"] = statistics.median(times) * 1e6
        can.close()
    out["per_cycle_us"] = out["row_put_us"] + out["before_cycle_us"] + 4.01 * out["frame_put_us"]
    return out


def one_run(seconds: float, record_dir: str | None, sets=()) -> dict:
    args = [sys.executable, "-m", "runtime.cli", "run", "--duration-s", str(seconds), "--json"]
    for item in sets:
        args += ["--set", item]
    args += ["--record", record_dir] if record_dir else ["--no-record"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(args, capture_output=True, text=True, timeout=seconds * 4 + 60, cwd=ROOT)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"run failed: {proc.stderr[-2000:]}")
    s = json.loads(proc.stdout)
    loop = s["loop"]
    cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {
        "cycles": s["cycles"], "fault": s["fault"],
        "compute_p50": loop["compute_us"]["p50"], "compute_p99": loop["compute_us"]["p99"],
        "compute_p99_9": loop["compute_us"]["p99_9"], "jitter_p99": loop["period_jitter_us"]["p99"],
        "overruns_own": loop["overruns_own"], "missed_own": loop["missed_own"],
        "loop_cpu_pct": loop["cpu_pct"],
        # The process as a whole (start-up included, same in both): CPU per cycle.
        "process_cpu_us_per_cycle": cpu_s / s["cycles"] * 1e6,
        "rows_dropped": s.get("recording", {}).get("rows_dropped"),
        "frames_dropped": s.get("recording", {}).get("frames_dropped"),
    }


def end_to_end(seconds: float, pairs: int, sets=()) -> dict:
    runs = {"record": [], "no record": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(pairs):
            order = ("record", "no record") if i % 2 == 0 else ("no record", "record")
            for kind in order:
                runs[kind].append(one_run(seconds, tmp if kind == "record" else None, sets))
                print(f"  {kind:9s} {runs[kind][-1]}", file=sys.stderr)
    return runs


def _csv_size(job):
    from runtime.config.tree import load_config
    from runtime.sim.lockstep import simulate_over_bus
    from runtime.sim.report import write_signals

    controller, case, tmp, sets = job
    result = simulate_over_bus(load_config(sets=list(sets)), controller, case)
    return os.path.getsize(write_signals(result, Path(tmp)))


def sizes(sets=()) -> list[tuple]:
    """`sim --out` of the 12 runs, against the CSV the same runs made before records."""
    from concurrent.futures import ProcessPoolExecutor

    jobs = [(c, k) for k in (1, 2, 3, 4) for c in ("arcnn", "arc", "pid")]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sim"
        subprocess.run([sys.executable, "-m", "runtime.cli", "sim", "--out", str(out), "--no-report", "--quiet",
                        *(a for x in sets for a in ("--set", x))], check=True, capture_output=True, cwd=ROOT)
        with ProcessPoolExecutor(2) as pool:
            csv = list(pool.map(_csv_size, [(c, k, tmp, tuple(sets)) for c, k in jobs]))
        rows = []
        for (c, k), n in zip(jobs, csv):
            d = out / f"{c}_case{k}"
            rows.append((c, k, n, (d / "signals.npy.xz").stat().st_size, (d / "can.blf").stat().st_size))
    return rows


def median(rs, key):
    vals = [r[key] for r in rs if r[key] is not None]
    return statistics.median(vals) if vals else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="configuration override for both kinds of run, e.g. loop.gil_switch_interval_s=5e-5")
    ap.add_argument("--no-loop-path", action="store_true", help="part 2 only")
    ap.add_argument("--sizes", action="store_true", help="only: signal-log and CAN-log sizes of `sim --out` "
                    "against the CSV of the same 12 runs")
    args = ap.parse_args()
    if args.sizes:
        rows = sizes(args.set)
        print("| run | CSV MB | signals.npy.xz MB | ratio | can.blf MB |\n|---|---:|---:|---:|---:|")
        for c, k, n, sig, blf in rows:
            print(f"| {c} case {k} | {n / 1e6:.2f} | {sig / 1e6:.2f} | {sig / n:.3f} | {blf / 1e6:.2f} |")
        n, sig, blf = (sum(r[i] for r in rows) for i in (2, 3, 4))
        print(f"| all 12 | {n / 1e6:.1f} | {sig / 1e6:.1f} | {sig / n:.3f} | {blf / 1e6:.1f} |")
        return
    lp = None
    if not args.no_loop_path:
        with tempfile.TemporaryDirectory() as tmp:
            lp = loop_path(Path(tmp))
    runs = end_to_end(args.seconds, args.pairs, args.set)
    if args.json:
        print(json.dumps({"loop_path": lp, "runs": runs}, indent=2))
        return
    if lp is not None:
        print(f"## Loop path, per call (µs), {os.cpu_count()} CPUs\n")
        print("| call | µs |\n|---|---:|")
        for k, lab in (("row_build_us", "CycleRecorder.row (build the row only)"),
                       ("row_put_us", "CycleRecorder.put (row + SignalWriter.put)"),
                       ("before_cycle_us", "LoopRecording.before_cycle"),
                       ("frame_put_us", "CanRecorder.put (the link's tap), per frame"),
                       ("per_cycle_us", "per cycle: put + before_cycle + 4.01 frames")):
            print(f"| {lab} | {lp[k]:.2f} |")
    sets = "".join(f" --set {x}" for x in args.set)
    print(f"\n## `arcnn-hil run --duration-s {args.seconds:g}{sets}`, 1 kHz, medians of {args.pairs} runs each\n")
    keys = (("compute_p50", "compute p50 µs"), ("compute_p99", "compute p99 µs"), ("compute_p99_9", "compute p99.9 µs"),
            ("jitter_p99", "period jitter p99 µs"), ("overruns_own", "own overruns"),
            ("loop_cpu_pct", "loop thread CPU %"), ("process_cpu_us_per_cycle", "process CPU µs/cycle"),
            ("rows_dropped", "rows dropped"), ("frames_dropped", "frames dropped"))
    print("| | " + " | ".join(lab for _, lab in keys) + " |")
    print("|---|" + "---:|" * len(keys))
    for kind, rs in runs.items():
        cells = []
        for k, _ in keys:
            v = median(rs, k)
            cells.append("—" if v is None else (f"{v:.1f}" if isinstance(v, float) else str(v)))
        print(f"| {kind} | " + " | ".join(cells) + " |")
    print("\nfaults:", {kind: [r["fault"] for r in rs] for kind, rs in runs.items()})


if __name__ == "__main__":
    main()

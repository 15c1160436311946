#!/usr/bin/env python3
"""Cost of recording: loop-path puts, writer throughput, file sizes, what survives SIGKILL.

    python3 benchmarks/bench_record.py [--quick] [--no-sizes] [--no-kill]

Prints Markdown tables:

* ns per ``CanRecorder.put`` (the CanLink tap) and per ``SignalWriter.put``
  (19 ``sim`` columns; 26 columns as a daemon row might have), median of
  repeats of a timed loop, the loop's own overhead not subtracted;
* a virtual-bus ``send`` + ``recv`` with and without the tap on both ends;
* writer-thread throughput (frames/s per CAN format, rows/s of the signal
  log), i.e. the GIL time the writer needs per frame or row;
* bytes per frame per CAN format; signal-log bytes per row and the ratio to
  today's ``%.9g`` CSV for the 12 ``sim`` runs of the emulated rig;
* SIGKILL: a child writes 1 kHz of frames and rows, is killed at a random
  time; the age of the newest frame/row that reads back (``read_frames`` /
  ``read_records``), over several kills.
"""
from __future__ import annotations

import argparse
import datetime
import io
import os
import platform
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from drivers.canlog import FORMATS, CanRecorder, read_frames  # noqa: E402
from runtime.record.reader import read_records  # noqa: E402
from runtime.record.signals import SignalWriter  # noqa: E402


def ns_per_call(fn, number: int, repeat: int) -> float:
    return statistics.median(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e9


def bench_puts(tmp: Path, number: int, repeat: int) -> None:
    """Rings of the default sizes, emptied before each timed loop (the writer threads not started)."""
    print("## Loop-path cost\n")
    print("| call | ns per call |")
    print("|---|---:|")
    rec = CanRecorder(tmp / "p.blf", start=False)
    number = min(number, rec.capacity)
    data = bytes(8)
    t = time.monotonic_ns()

    def can_put():
        rec.put(t, 0x101, data, True)

    times = []
    for _ in range(repeat):
        rec._tail = rec._head  # noqa: SLF001 - empty the ring between timed loops
        times.append(timeit.timeit(can_put, number=number))
    assert rec.dropped == 0
    print(f"| `CanRecorder.put` (8-byte frame) | {statistics.median(times) / number * 1e9:.0f} |")
    rec._tail = rec._head  # noqa: SLF001
    rec.close()

    for ncols, label in ((19, "19 columns (sim), t/position f8, rest f4"), (26, "26 columns (daemon-like), 4 ints")):
        cols = [f"c{i}" for i in range(ncols)]
        dtypes = ["f8", "f8"] + ["f4"] * (ncols - 2)
        if ncols == 26:
            dtypes[-4:] = ["u1", "u2", "i4", "i4"]
        w = SignalWriter(tmp / f"s{ncols}.npy.xz", cols, dtypes, start=False)
        row = tuple(0.1 * i for i in range(ncols - (4 if ncols == 26 else 0))) + ((1, 2, 300, -40) if ncols == 26 else ())
        times = []
        for _ in range(repeat):
            w._tail = w._head  # noqa: SLF001
            times.append(timeit.timeit(lambda: w.put(row), number=min(number, w.capacity_rows)))
        assert w.dropped == 0 and w.rejected == 0
        print(f"| `SignalWriter.put`, {label} | {statistics.median(times) / min(number, w.capacity_rows) * 1e9:.0f} |")
        w._tail = w._head  # noqa: SLF001
        w.close()
    loop = ns_per_call(lambda: None, number, repeat)
    print(f"| (an empty call through `timeit`, included above) | {loop:.0f} |\n")


def bench_loop_latency(tmp: Path, seconds: float) -> None:
    """A 1 kHz thread (4 frames + 1 row a cycle) with and without recorders: wake-up lateness."""
    import threading

    print(f"## A 1 kHz loop thread, {seconds:g} s each, switch interval 200 µs (the RT set-up's)\n")
    print("Each cycle: sleep to the deadline, then 4 `CanRecorder.put` + 1 `SignalWriter.put` (26 columns). "
          "Lateness = monotonic time after `sleep` returned (GIL reacquired) minus the deadline.\n")
    print("| recorders | cycles | lateness p50 µs | p99 µs | p99.9 µs | max µs | put time p50 µs | p99 µs |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    old = sys.getswitchinterval()
    sys.setswitchinterval(2e-4)
    try:
        for label in ("none (puts to a stub)", "BLF + signals, writer threads running",
                      "ASC + signals, writer threads running"):
            class Stub:
                def put(self, *a):
                    return True
            if label.startswith("none"):
                can_rec, sig = Stub(), Stub()
            else:
                ext = ".blf" if label.startswith("BLF") else ".asc"
                can_rec = CanRecorder(tmp / f"lat{ext}")
                cols = [f"c{i}" for i in range(26)]
                sig = SignalWriter(tmp / "lat.npy.xz", cols, ["f8", "f8"] + ["f4"] * 20 + ["u1", "u2", "i4", "i4"])
            row = tuple(0.1 * i for i in range(22)) + (1, 2, 300, -40)
            late, busy = [], []
            data = bytes(8)

            def loop():
                mono = time.monotonic_ns
                period = 1_000_000
                deadline = mono() + period
                end = deadline + int(seconds * 1e9)
                while deadline < end:
                    d = deadline - mono()
                    if d > 0:
                        time.sleep(d * 1e-9)
                    t = mono()
                    late.append(t - deadline)
                    for cid in (0x101, 0x102, 0x201, 0x301):
                        can_rec.put(t, cid, data, cid < 0x200)
                    sig.put(row)
                    busy.append(mono() - t)
                    deadline += period

            th = threading.Thread(target=loop)
            th.start()
            th.join()
            if not label.startswith("none"):
                cs, ss = can_rec.close(), sig.close()
                assert cs["dropped"] == 0 and ss["dropped"] == 0, (cs, ss)
            late.sort()
            busy.sort()
            q = lambda v, p: v[min(len(v) - 1, int(p * len(v)))] / 1e3  # noqa: E731
            print(f"| {label} | {len(late)} | {q(late, .5):.0f} | {q(late, .99):.0f} | {q(late, .999):.0f} | "
                  f"{late[-1] / 1e3:.0f} | {q(busy, .5):.1f} | {q(busy, .99):.1f} |")
    finally:
        sys.setswitchinterval(old)
    print()


def bench_link(tmp: Path, number: int, repeat: int) -> None:
    import uuid

    from drivers.bus import BusConfig, open_link

    print("## CanLink send + recv, virtual bus\n")
    print("| tap | µs per send+recv |")
    print("|---|---:|")
    cfg = BusConfig(interface="virtual", channel=f"bench-{uuid.uuid4().hex[:8]}")
    with open_link(cfg) as a, open_link(cfg) as b:
        data = bytes(8)

        def rt():
            a.send(0x101, data)
            b.recv(0.01)

        base = statistics.median(timeit.repeat(rt, number=number, repeat=repeat)) / number * 1e6
        # the loop-path cost alone: recorders whose writer threads are not running
        # (their GIL time per frame is in the writer table below)
        ra = CanRecorder.for_link(a, tmp / "a.blf", start=False)
        rb = CanRecorder.for_link(b, tmp / "b.blf", start=False)
        times = []
        for _ in range(repeat):
            ra._tail, rb._tail = ra._head, rb._head  # noqa: SLF001 - empty rings between timed loops
            times.append(timeit.timeit(rt, number=number))
        tapped = statistics.median(times) / number * 1e6
        assert ra.dropped == 0 and rb.dropped == 0
        ra._tail, rb._tail = ra._head, rb._head  # noqa: SLF001
        ra.close()
        rb.close()
        print(f"| none | {base:.2f} |")
        print(f"| CanRecorder on both links (puts only) | {tapped:.2f} |\n")


def bench_writers(tmp: Path, n: int) -> None:
    print("## Writer thread throughput and size\n")
    print("| log | items | throughput | µs per item (GIL held by the writer) | bytes per item |")
    print("|---|---:|---:|---:|---:|")
    rng = random.Random(1)
    t0 = time.monotonic_ns()
    # a 1 kHz rig: 4 frames a cycle (2 sensor frames in, valve out, status)
    frames = [(t0 + (i // 4) * 1_000_000 + (i % 4) * 50_000, (0x101, 0x102, 0x201, 0x301)[i % 4],
               bytes(rng.randrange(256) for _ in range(8)), i % 4 < 2) for i in range(n)]
    for ext in FORMATS:
        rec = CanRecorder(tmp / f"w{ext}", capacity=1 << 21, start=False)
        for f in frames:
            rec.put(*f)
        w0 = time.perf_counter()
        rec.close()
        dt = time.perf_counter() - w0
        size = (tmp / f"w{ext}").stat().st_size
        print(f"| CAN `{ext}` | {n} | {n / dt:,.0f} frames/s | {dt / n * 1e6:.1f} | {size / n:.1f} |")
    import numpy as np

    from runtime.config.tree import load_config
    from runtime.sim.runs import simulate

    run = simulate(load_config(ROOT / "configs" / "emulated-rig.yaml"), "arcnn", 1, "direct")
    sig, SIGNALS = run.signals, tuple(run.columns)
    rows = sig.tolist()
    w = SignalWriter(tmp / "w.npy.xz", SIGNALS, {"t": "f8", "position_m": "f8"} | {c: "f4" for c in SIGNALS[2:]},
                     capacity_rows=1 << 15, max_block_rows=500, start=False)
    for r in rows:
        w.put(r)
    w0 = time.perf_counter()
    w.close()
    dt = time.perf_counter() - w0
    size = w.path.stat().st_size
    print(f"| signals `.npy.xz`, 19 columns, blocks of 500 rows | {len(rows)} | {len(rows) / dt:,.0f} rows/s | "
          f"{dt / len(rows) * 1e6:.1f} (lzma releases the GIL) | {size / len(rows):.1f} |")
    t1 = time.perf_counter()
    np.load(__import__("lzma").open(w.path))
    print(f"\n`np.load(lzma.open(...))` of those 20 000 rows: {(time.perf_counter() - t1) * 1e3:.0f} ms\n")


def bench_sizes() -> None:
    import lzma

    import numpy as np

    from runtime.config.tree import load_config
    from runtime.sim.runs import simulate

    print("## Signal log size against today's CSV (`sim --out`, '%.9g'), 20 000 rows each\n")
    print("| run | CSV B/row | npy.xz B/row (t, position f8) | ratio | all-f8 ratio |")
    print("|---|---:|---:|---:|---:|")
    cfg = load_config(ROOT / "configs" / "emulated-rig.yaml")
    ratios = []
    with tempfile.TemporaryDirectory() as d:
        for ctl in ("arcnn", "arc", "pid"):
            for case in (1, 2, 3, 4):
                run = simulate(cfg, ctl, case, "direct")
                sig, SIGNALS = run.signals, tuple(run.columns)
                buf = io.StringIO()
                buf.write(",".join(SIGNALS) + "\r\n")
                for row in sig:
                    buf.write(",".join(f"{x:.9g}" for x in row) + "\r\n")
                csv_bytes = len(buf.getvalue())
                out = []
                for dt in ({c: ("f8" if c in ("t", "position_m") else "f4") for c in SIGNALS}, "f8"):
                    w = SignalWriter(Path(d) / "s.npy.xz", SIGNALS, dt, capacity_rows=1 << 15,
                                     max_block_rows=500, start=False)
                    for r in sig.tolist():
                        w.put(r)
                    w.close()
                    out.append(w.path.stat().st_size)
                    assert len(np.load(lzma.open(w.path))) == len(sig)
                ratios.append(out[0] / csv_bytes)
                print(f"| {ctl} case {case} | {csv_bytes / len(sig):.0f} | {out[0] / len(sig):.1f} | "
                      f"{out[0] / csv_bytes:.3f} | {out[1] / csv_bytes:.3f} |")
    print(f"\nratio min {min(ratios):.3f}, median {statistics.median(ratios):.3f}, max {max(ratios):.3f}\n")


_KILL_CHILD = r"""
import sys, time, math
from drivers.canlog import CanRecorder
from runtime.record.signals import SignalWriter
out = sys.argv[1]
recs = [CanRecorder(f"{out}/kill{ext}") for ext in (".blf", ".asc", ".log", ".csv")]
w = SignalWriter(f"{out}/kill.npy.xz", ["k", "t"], ["i8", "f8"])
print("ready", flush=True)
k = 0
next_t = time.monotonic()
while True:
    t = time.monotonic_ns()
    for r in recs:
        r.put(t, 0x123, k.to_bytes(4, "little"), True)
    w.put((k, time.time()))
    k += 1
    next_t += 1e-3
    d = next_t - time.monotonic()
    if d > 0:
        time.sleep(d)
"""


def bench_kill(kills: int) -> None:
    print(f"## SIGKILL: age of the newest frame/row read back ({kills} kills, 1 kHz, killed 1.5-3 s in)\n")
    ages: dict[str, list[float]] = {ext: [] for ext in (*FORMATS, ".npy.xz", ".npy.xz (np.load)")}
    rng = random.Random(7)
    import lzma

    import numpy as np

    for _ in range(kills):
        with tempfile.TemporaryDirectory() as d:
            child = subprocess.Popen([sys.executable, "-c", _KILL_CHILD, d], cwd=ROOT, stdout=subprocess.PIPE, text=True)
            child.stdout.readline()
            time.sleep(rng.uniform(1.5, 3.0))
            t_kill = time.time()
            os.kill(child.pid, signal.SIGKILL)
            child.wait()
            for ext in FORMATS:
                frames = read_frames(Path(d) / f"kill{ext}").frames
                ages[ext].append(t_kill - frames[-1].timestamp if frames else float("inf"))
            rec = read_records(Path(d) / "kill.npy.xz").records
            ages[".npy.xz"].append(t_kill - rec["t"][-1] if len(rec) else float("inf"))
            a = np.load(lzma.open(Path(d) / "kill.npy.xz"))
            ages[".npy.xz (np.load)"].append(t_kill - a["t"][-1] if len(a) else float("inf"))
    print("| log | newest surviving item, age at the kill: median | max |")
    print("|---|---:|---:|")
    for ext, v in ages.items():
        print(f"| {ext} | {statistics.median(v):.2f} s | {max(v):.2f} s |")
    print()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer iterations (smoke run)")
    ap.add_argument("--no-sizes", action="store_true", help="skip the 12-run size table (~10 s)")
    ap.add_argument("--no-kill", action="store_true", help="skip the SIGKILL measurement")
    args = ap.parse_args()
    number, repeat = (20_000, 3) if args.quick else (200_000, 7)
    print(f"{datetime.date.today().isoformat()}, {platform.python_implementation()} {platform.python_version()}, "
          f"{platform.machine()}, {os.cpu_count()} CPUs\n")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        bench_puts(tmp, number, repeat)
        bench_link(tmp, number // 20, repeat)
        bench_writers(tmp, 20_000 if args.quick else 100_000)
        bench_loop_latency(tmp, 3.0 if args.quick else 10.0)
    if not args.no_sizes:
        bench_sizes()
    if not args.no_kill:
        bench_kill(3 if args.quick else 10)


if __name__ == "__main__":
    main()

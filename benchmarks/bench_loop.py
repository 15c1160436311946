#!/usr/bin/env python3
"""Pacer timing on this machine: wake lateness and period jitter at 1 and 2 kHz.

    python3 benchmarks/bench_loop.py [--seconds 10] [--rates 1000 2000]
                                     [--cpu 1] [--priority 80] [--compare-other] [--json]

Runs :func:`runtime.rt.latency_test.run_latency_test` (the daemon's pacer with
its real-time set-up: SCHED_FIFO, mlockall, gc freeze where granted) for each
rate and prints a Markdown table: scheduling latency (cycles that slept,
machine stalls excluded) p50/p99/p99.9/max, period jitter |T-T0| p99/max,
missed deadlines own/stall, the longest stall, loop-thread CPU % and what
real-time set-up was granted.  ``--compare-other`` adds the same runs under
SCHED_OTHER (priority 0).  Numbers are in µs.
"""
from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from runtime.rt.latency_test import run_latency_test  # noqa: E402
from runtime.rt.pacer import LoopConfig  # noqa: E402


def fmt(v) -> str:
    if v is None:
        return "-"
    return f"{v:.1f}" if v >= 10 else f"{v:.2f}"


def row(r: dict) -> str:
    loop, t = r["loop"], r["test"]
    s, j = loop["sched_latency_us"], loop["period_jitter_clean_us"]
    fifo = next((it for it in r["realtime"] if it["name"] == "sched_fifo"), None)
    policy = f"FIFO {t['rt_priority']}" if fifo and fifo["granted"] else "OTHER"
    locked = next((it["granted"] for it in r["realtime"] if it["name"] == "mlockall"), False)
    return (
        f"| {t['rate_hz']:g} Hz | {policy}{' +mlock' if locked else ''} | {loop['cycles']} | "
        f"{fmt(s['p50'])} | {fmt(s['p99'])} | {fmt(s['p99_9'])} | {fmt(s['max'])} | "
        f"{fmt(j['p99'])} | {fmt(j['max'])} | {loop['missed_own']}/{loop['missed_stall']} | "
        f"{loop['stall_events']} ({fmt(loop['longest_stall_us'] / 1000.0)} ms) | "
        f"{fmt(loop['cpu_pct'])} | {r['verdict']['band']} |"
    )


HEADER = (
    "| rate | policy | cycles | sched p50 | sched p99 | sched p99.9 | sched max | jitter p99 | jitter max "
    "| missed own/stall | stalls (longest) | CPU % | band |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rates", type=float, nargs="+", default=[1000.0, 2000.0])
    ap.add_argument("--priority", type=int, default=80)
    ap.add_argument("--cpu", type=int, nargs="*", default=[])
    ap.add_argument("--spin-margin-us", type=float, default=200.0)
    ap.add_argument("--compare-other", action="store_true", help="also run under SCHED_OTHER")
    ap.add_argument("--json", action="store_true", help="print the raw reports as a JSON list")
    args = ap.parse_args(argv)

    priorities = [args.priority] + ([0] if args.compare_other and args.priority else [])
    reports = []
    for prio in priorities:
        for rate in args.rates:
            cfg = LoopConfig(rt_priority=prio, cpu_affinity=tuple(args.cpu),
                             spin_margin_s=args.spin_margin_us * 1e-6)
            reports.append(run_latency_test(rate, args.seconds, cfg))
    if args.json:
        print(json.dumps(reports))
        return 0
    print(f"# bench_loop — {datetime.date.today()} — {platform.node()} — {platform.platform()} — "
          f"Python {platform.python_version()}")
    print(f"{args.seconds:g} s per run, spin margin {args.spin_margin_us:g} µs, CPUs {args.cpu or 'any'}; "
          "sched = wake lateness of cycles that slept, machine stalls excluded; "
          "jitter = |T - T0| without stall cycles; all in µs\n")
    print(HEADER)
    for r in reports:
        print(row(r))
    for r in reports[:1]:
        print("\nreal-time set-up (first run):")
        for it in r["realtime"]:
            print(f"  {'ok  ' if it['granted'] else ('WARN' if it['requested'] else '--  ')} {it['name']}: {it['detail']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

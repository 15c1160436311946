"""``arcnn-hil latency-test``: qualify a machine for the 1 kHz loop.

Like LinuxCNC's ``latency-test``: run the very pacer the daemon uses
(:class:`runtime.rt.pacer.Pacer`, sleep-then-spin, same real-time set-up) at a
fixed rate for a while, optionally with synthetic per-cycle work, and report
how late the thread wakes up.  Run it on the rig, with the rig's usual load,
for minutes rather than seconds (worst cases are rare).

What is measured
----------------
* **scheduling latency**: ``wake - deadline`` of cycles that actually slept
  until their deadline, excluding cycles attributed to a machine stall (see
  :mod:`runtime.rt.pacer` for the attribution rule).  This is the number the
  verdict uses.
* **wake latency (all)** and **period jitter** ``|T - T0|`` (all cycles and
  without stall cycles), **compute time** of the synthetic work.
* **missed deadlines**, split into *own overruns* (the work took longer than
  the period) and *machine stalls* (the process was not scheduled), with the
  longest stall; **CPU use** of the loop thread (the spin margin is spent
  busy-waiting on purpose).

Verdict bands (``verdict.band``)
--------------------------------
``good``     scheduling-latency p99 <= 10 µs and max <= 100 µs.  10 µs is 1 %
             of a 1 kHz period: for a servo axis with ~50 Hz closed-loop
             bandwidth that is 0.2° of extra phase lag, and velocity estimates
             by differences see <= 1 % sample-time error.
``usable``   p99 <= 50 µs (5 % of the period, ~1° at 50 Hz) and max <= half a
             period (a late wake still leaves half the compute budget).
``poor``     anything worse: the loop will run, but jitter adds noise to the
             derivative terms and eats the compute budget; fix the machine
             (PREEMPT_RT kernel, isolcpus, SMI/power management in BIOS).
``unfit``    a single machine stall longer than ``stall_fault_s``: the daemon
             would latch its stall fault on this machine.
``no-data``  no cycle slept (e.g. the synthetic work fills the period).

Machine stalls shorter than ``stall_fault_s`` are excluded from the band and
reported beside it: on a VM whose host stalls the vCPU they are expected and
visible as ``missed_stall``; on a rig there should be none.  The thresholds
are absolute (they were chosen for 1 kHz); the report also prints p99 as a
percentage of the period for other rates.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from typing import Any

from runtime.app import EXIT_CHECK, MAX_DURATION_S
from runtime.config.schema import ConfigError, build, to_dict
from runtime.record import jsonsafe
from runtime.rt.rtsetup import RtItem, format_items, realtime_applied, realtime_section
from runtime.rt.histogram import DISPLAY_EDGES_NS
from runtime.rt.housekeeping import Housekeeping
from runtime.rt.pacer import Clock, LoopConfig, Pacer

__all__ = ["run_latency_test", "format_report", "verdict", "register", "main", "REPORT_SCHEMA", "BANDS"]

REPORT_SCHEMA = "arcnn-hil.latency-test/1"

#: (band, p99 limit µs, max limit µs or None for "half a period")
BANDS = (("good", 10.0, 100.0), ("usable", 50.0, None))

#: Longest synthetic work a cycle (beyond it one cycle's work never ends: a hang);
#: the longest run is the command line's (runtime.app.MAX_DURATION_S).
MAX_WORK_US = 1e6


def _config_for(rate_hz: float, cfg: LoopConfig | None) -> LoopConfig:
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
        raise ConfigError("rate_hz", f"{rate_hz!r} must be a positive number")
    base = to_dict(cfg if cfg is not None else LoopConfig())
    base["period_s"] = 1.0 / rate_hz
    return build(LoopConfig, base, "loop")


def run_latency_test(
    rate_hz: float,
    duration_s: float,
    cfg: LoopConfig | None = None,
    clock: Clock | None = None,
    work: Callable[[int], None] | None = None,
    *,
    realtime: bool | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    progress_interval_s: float = 1.0,
) -> dict[str, Any]:
    """Run the pacer at ``rate_hz`` for ``duration_s`` and return the report dict.

    ``cfg`` supplies everything but the period (priority, CPUs, spin margin,
    faults); ``clock`` is injected for tests (then ``realtime`` defaults to
    False and nothing of the process is changed); ``work(cycle)`` runs once per
    cycle between ``wait()`` and ``end_cycle()``.  With ``realtime`` the
    real-time set-up is applied for the run and restored afterwards.
    ``progress(loop_summary)`` is called from a housekeeping thread.

    Keys: ``schema, test, realtime, loop, verdict`` — ``loop`` is
    :meth:`runtime.rt.pacer.LoopStats.summary` with ``bins``.
    """
    if not (math.isfinite(duration_s) and 0 < duration_s <= MAX_DURATION_S):
        raise ConfigError("duration_s", f"{duration_s!r}; allowed (0, {MAX_DURATION_S:g}] s")
    cfg = _config_for(rate_hz, cfg)
    injected = clock is not None
    if realtime is None:
        realtime = not injected
    pacer = Pacer.from_config(cfg, clock)
    duration_ns = int(round(duration_s * 1e9))

    def loop() -> None:
        pacer.start()
        end = pacer.stats.start_ns + duration_ns
        wait, end_cycle = pacer.wait, pacer.end_cycle
        while pacer.next_deadline_ns <= end:
            wait()
            if work is not None:
                work(pacer.cycle)
            end_cycle()

    hk = None
    if progress is not None:
        hk = Housekeeping(pacer.stats.summary, progress, progress_interval_s)
    items: list[RtItem] = []
    try:
        if realtime:
            with realtime_applied(cfg) as items:
                if hk is not None:
                    hk.start()
                with realtime_section():
                    loop()
        else:
            if hk is not None:
                hk.start()
            loop()
    finally:
        if hk is not None:
            hk.stop()
    if hk is not None:
        hk.check()

    loop_summary = pacer.stats.summary(bins=True)
    report: dict[str, Any] = {
        "schema": REPORT_SCHEMA,
        "test": {
            "rate_hz": float(rate_hz),
            "period_us": round(cfg.period_s * 1e6, 3),
            "duration_s": float(duration_s),
            "spin_margin_us": round(cfg.spin_margin_s * 1e6, 3),
            "rt_priority": cfg.rt_priority,
            "cpu_affinity": list(cfg.cpu_affinity),
            "work": work is not None,
            "clock": "injected" if injected else "monotonic",
            "stall_fault_s": cfg.stall_fault_s,
        },
        "realtime": [
            {"name": it.name, "granted": it.granted, "requested": it.requested, "detail": it.detail}
            for it in items
        ],
        "loop": loop_summary,
    }
    report["verdict"] = verdict(report)
    return report


def verdict(report: dict[str, Any]) -> dict[str, Any]:
    """``{"band": ..., "reasons": [...]}`` for a report; see the module doc."""
    loop = report["loop"]
    test = report["test"]
    sched = loop["sched_latency_us"]
    period_us = loop["period_us"]
    reasons: list[str] = []
    stall_fault_us = test.get("stall_fault_s", 0.5) * 1e6

    if loop["stall_events"]:
        reasons.append(
            f"{loop['stall_events']} machine stall(s) skipped {loop['missed_stall']} deadline(s), "
            f"longest {loop['longest_stall_us'] / 1000.0:.2f} ms (excluded from the band)"
        )
    if loop["overruns_own"] and test.get("work"):
        reasons.append(
            f"the work overran the period in {loop['overruns_own']} cycle(s) "
            f"({loop['missed_own']} deadline(s) skipped): reduce the work, not a machine property"
        )
    elif loop["overruns_own"]:
        # No work: the cycle is a few µs of bookkeeping, so an "own" overrun is a
        # stall that the hypervisor charged to the thread's CPU time (runtime.rt.pacer,
        # attribution limitation 3).  Reported, not excluded from anything.
        reasons.append(
            f"{loop['overruns_own']} cycle(s) looked like own overruns although there is no work "
            f"({loop['missed_own']} deadline(s) skipped): stalls charged to the thread's CPU time "
            "by the hypervisor"
        )
    refused_items = [r["name"] for r in report.get("realtime", []) if r["requested"] and not r["granted"]]
    if refused_items:
        reasons.append(f"real-time set-up refused: {', '.join(refused_items)} (numbers are not representative)")

    if loop["longest_stall_us"] > stall_fault_us:
        band = "unfit"
        reasons.insert(0, f"a stall of {loop['longest_stall_us'] / 1000.0:.1f} ms exceeds stall_fault_s "
                          f"({stall_fault_us / 1000.0:.0f} ms): the controller would fault")
    elif not sched["count"]:
        band = "no-data"
        reasons.insert(0, "no cycle slept until its deadline")
    else:
        band = "poor"
        for name, p99_lim, max_lim in BANDS:
            lim = max_lim if max_lim is not None else period_us / 2.0
            if sched["p99"] <= p99_lim and sched["max"] <= lim:
                band = name
                break
        reasons.insert(0, f"scheduling latency p99 {sched['p99']:.1f} µs "
                          f"({100.0 * sched['p99'] / period_us:.1f} % of the period), max {sched['max']:.1f} µs")
    return {"band": band, "reasons": reasons}


# --------------------------------------------------------------------------- report
def _fmt_us(v: float | None) -> str:
    if v is None:
        return "-"
    if v >= 10_000:
        return f"{v / 1000.0:.1f} ms"
    return f"{v:.1f} µs" if v >= 10 else f"{v:.2f} µs"


def _stats_line(label: str, s: dict[str, Any]) -> str:
    return (f"  {label:<34} p50 {_fmt_us(s['p50']):>9}  p99 {_fmt_us(s['p99']):>9}  "
            f"p99.9 {_fmt_us(s['p99_9']):>9}  max {_fmt_us(s['max']):>9}  (n={s['count']})")


def _edge_label(ns: float) -> str:
    if ns >= 1e9:
        return f"{ns / 1e9:g} s"
    if ns >= 1e6:
        return f"{ns / 1e6:g} ms"
    return f"{ns / 1e3:g} µs"


def _bars(title: str, counts: list[int], width: int = 40) -> list[str]:
    edges = list(DISPLAY_EDGES_NS)
    nz = [i for i, c in enumerate(counts) if c]
    lines = [f"  {title} (bar length ~ log10 count)"]
    if not nz:
        return lines + ["    (no samples)"]
    top = math.log10(max(counts) + 1)
    for i in range(nz[0], nz[-1] + 1):
        if i == 0:
            label = f"< {_edge_label(edges[0])}"
        elif i == len(edges):
            label = f">= {_edge_label(edges[-1])}"
        else:
            label = f"{_edge_label(edges[i - 1])} - {_edge_label(edges[i])}"
        c = counts[i]
        n = int(round(width * math.log10(c + 1) / top)) if c else 0
        lines.append(f"    {label:>17} |{'#' * n:<{width}}| {c}")
    return lines


def format_report(summary: dict[str, Any]) -> str:
    """Human-readable report of :func:`run_latency_test`'s result."""
    t, loop, v = summary["test"], summary["loop"], summary["verdict"]
    cpu = "-" if loop["cpu_pct"] is None else f"{loop['cpu_pct']:.1f} %"
    out = [
        f"arcnn-hil latency test: {t['rate_hz']:g} Hz (period {t['period_us']:g} µs), "
        f"{loop['elapsed_s']:.1f} s, {loop['cycles']} cycles, loop-thread CPU {cpu} "
        f"(spin margin {t['spin_margin_us']:g} µs)",
    ]
    if summary.get("realtime"):
        out.append("real-time set-up:")
        out.append(format_items([RtItem(r["name"], r["granted"], r["detail"], r["requested"])
                                 for r in summary["realtime"]]))
    elif t["clock"] == "injected":
        out.append("real-time set-up: not applied (injected clock)")
    out.append("latency:")
    out.append(_stats_line("scheduling (slept, no stalls)", loop["sched_latency_us"]))
    out.append(_stats_line("wake lateness (all cycles)", loop["wake_latency_us"]))
    out.append(_stats_line("period jitter |T-T0| (no stalls)", loop["period_jitter_clean_us"]))
    out.append(_stats_line("period jitter |T-T0| (all)", loop["period_jitter_us"]))
    if t["work"]:
        out.append(_stats_line("compute (work)", loop["compute_us"]))
    out.append(
        f"  period error min {_fmt_us(loop['period_error_min_us'])}, max {_fmt_us(loop['period_error_max_us'])}"
    )
    out.append(
        f"missed deadlines: {loop['missed_total']} (own overrun {loop['missed_own']}, "
        f"machine stall {loop['missed_stall']} in {loop['stall_events']} stall(s), "
        f"longest stall {_fmt_us(loop['longest_stall_us'])}); own overrun cycles {loop['overruns_own']}"
    )
    if loop["faults"]:
        out.append(f"faults latched: {', '.join(loop['faults'])}")
    bins = loop.get("bins")
    if bins:
        out.extend(_bars("scheduling latency histogram", bins["sched_latency"]))
        out.extend(_bars("period jitter histogram (all cycles)", bins["period_jitter"]))
    out.append(f"verdict: {v['band'].upper()}")
    out.extend(f"  - {r}" for r in v["reasons"])
    return "\n".join(out)


# --------------------------------------------------------------------------- CLI
def _burn(ns: int, _now=time.perf_counter_ns) -> None:
    end = _now() + ns
    while _now() < end:
        pass


def _cpu_list(text: str) -> tuple[int, ...]:
    try:
        cpus = tuple(int(x) for x in text.replace(" ", "").split(",") if x)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected CPU numbers like '1' or '1,3', got {text!r}") from None
    if not cpus:
        raise argparse.ArgumentTypeError("empty CPU list")
    return cpus


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``latency-test`` subcommand to an argparse ``subparsers`` object."""
    p = subparsers.add_parser(
        "latency-test",
        help="measure this machine's loop wake-up latency (qualify a rig)",
        description="Run the controller's pacer at a fixed rate and report wake-up latency, "
                    "period jitter, missed deadlines (own overrun vs machine stall) and a verdict. "
                    "Exit status 0 for 'good'/'usable', 4 (check failed) otherwise, 2 for bad arguments.",
    )
    p.add_argument("--rate-hz", type=float, default=1000.0, help="loop rate (default 1000)")
    p.add_argument("--duration-s", type=float, default=60.0, help="how long to run (default 60)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the report")
    p.add_argument("--priority", type=int, default=None,
                   help="SCHED_FIFO priority, 0 = stay SCHED_OTHER (default 80)")
    p.add_argument("--cpu", type=_cpu_list, default=None, help="pin the loop thread to CPU(s), e.g. 1 or 1,3")
    p.add_argument("--spin-margin-us", type=float, default=None,
                   help="sleep until deadline-margin, then spin (default 200)")
    p.add_argument("--work-us", type=float, default=0.0, help="synthetic on-CPU work per cycle (default 0)")
    p.set_defaults(func=main)
    return p


#: The loop keys the options set, for the error line.
_OPTION_OF = {"loop.spin_margin_s": "--spin-margin-us", "loop.rt_priority": "--priority",
              "loop.cpu_affinity": "--cpu"}


def check_options(args: argparse.Namespace) -> None:
    """The options' own ranges, each error naming its option (exit 2 in :func:`main`)."""
    period_lo, period_hi = LoopConfig.__dataclass_fields__["period_s"].metadata["range"]
    # At least two periods within the stall fault, which the test keeps at its default.
    rate_lo, rate_hi = max(1.0 / period_hi, 2.0 / LoopConfig().stall_fault_s), 1.0 / period_lo
    if not (math.isfinite(args.rate_hz) and rate_lo <= args.rate_hz <= rate_hi):
        raise ConfigError("--rate-hz", f"{args.rate_hz!r}; allowed [{rate_lo:g}, {rate_hi:g}] Hz "
                          "(two periods within loop.stall_fault_s, at least 10 µs each)")
    if not (math.isfinite(args.duration_s) and 0.0 < args.duration_s <= MAX_DURATION_S):
        raise ConfigError("--duration-s", f"{args.duration_s!r}; allowed (0, {MAX_DURATION_S:g}] s")
    if not (math.isfinite(args.work_us) and 0.0 <= args.work_us <= MAX_WORK_US):
        raise ConfigError("--work-us", f"{args.work_us!r}; allowed [0, {MAX_WORK_US:g}] µs")


def main(args: argparse.Namespace) -> int:
    overrides: dict[str, Any] = {}
    if args.priority is not None:
        overrides["rt_priority"] = args.priority
    if args.cpu is not None:
        overrides["cpu_affinity"] = list(args.cpu)
    if args.spin_margin_us is not None:
        overrides["spin_margin_s"] = args.spin_margin_us * 1e-6
    try:
        check_options(args)
        base = to_dict(LoopConfig())
        base["period_s"] = 1.0 / args.rate_hz
        base.update(overrides)
        try:
            cfg = build(LoopConfig, base, "loop")
        except ConfigError as exc:
            # Name the option that set the key (the key alone speaks of seconds where the option took µs).
            option = _OPTION_OF.get(exc.key_path.split("[")[0])
            if option is None:
                raise
            raise ConfigError(f"{option} ({exc.key_path})", exc.message) from None
        work_ns = int(args.work_us * 1000)
        work = (lambda _cycle: _burn(work_ns)) if work_ns > 0 else None
        show_progress = not args.json and sys.stderr.isatty()

        def progress(s: dict[str, Any]) -> None:
            sched = s["sched_latency_us"]
            sys.stderr.write(
                f"\r  {s['elapsed_s']:6.1f} s  cycles {s['cycles']:>8}  sched p99 {_fmt_us(sched['p99']):>9}  "
                f"max {_fmt_us(sched['max']):>9}  missed own/stall {s['missed_own']}/{s['missed_stall']}   "
            )
            sys.stderr.flush()

        summary = run_latency_test(args.rate_hz, args.duration_s, cfg, work=work,
                                   progress=progress if show_progress else None)
        if show_progress:
            sys.stderr.write("\n")
    except ConfigError as exc:
        print(f"arcnn-hil latency-test: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(jsonsafe.dumps(summary))  # valid JSON: a non-finite figure is null
    else:
        print(format_report(summary))
    return 0 if summary["verdict"]["band"] in ("good", "usable") else EXIT_CHECK

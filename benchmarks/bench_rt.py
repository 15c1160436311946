#!/usr/bin/env python3
"""The real daemon, two processes, over udp_multicast in a private network namespace: 1 and 2 kHz.

    python3 benchmarks/bench_rt.py [--seconds 60] [--rates 1000 2000]
                                   [--rig-sensor-timeout] [--gather F] [--overrun-streak N]
                                   [--json] [--out DIR]

For each rate: ``arcnn-hil plant`` (SCHED_FIFO 70 on the first CPU) and
``arcnn-hil control --auto-enable --duration-s N --json`` (on the second CPU;
it makes itself SCHED_FIFO 80) with the real ARCNN controller and the real
codec/E2E in the loop, inside ONE fresh private network namespace made by
tests/netns.py (udp_multicast frames are IP multicast and must never reach a
real interface).  The controller's JSON summary is read back and a Markdown
table printed.  Numbers are in µs unless a unit is given.

Configuration: configs/emulated-rig.yaml with, for every rate,

* ``bus: {interface: udp_multicast, channel: 239.74.163.2}``;
* ``supervisor.sensor_timeout_s: 0.5`` (as tests/test_two_process.py: this
  VM's host stalls one vCPU for 5-9 ms several times a minute, which with
  the rig's 5 ms latches SENSOR_TIMEOUT and leaves the rest of the run
  unarmed; ``--rig-sensor-timeout`` keeps 5 ms);

and for 2 kHz in addition

* ``loop.period_s: 5e-4``;
* ``bus.bus_load_limit_pct: 95``: runtime.frames.frame_rates counts SYNC,
  POSITION, PRESSURE and VALVE at the loop rate; worst-case classic-CAN load
  at 1 Mbit/s (the highest bitrate BusConfig allows; CAN FD is not modelled)
  is 45.3 % at 1 kHz and 90.3 % at 2 kHz (SYNC carries E2E), over the 60 % default limit, so
  `control` and `plant` would exit 3 (bus) at start-up;
* unchanged, checked: ``loop.spin_margin_s`` 2e-4 < 5e-4;
  ``loop.stall_fault_s`` 0.5 >= 2 periods; status frames stay at 0.1 s
  (``node.status_period_s``, ``emulator.status_period_s``; every 200th
  cycle); frames.yaml nominal periods (1 ms) only enter the bus-load check
  for the two status frames and the E2E checkers' default freshness
  timeout, which the supervisor does not use.
"""
from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import _rt_common as rt  # noqa: E402


def config_for(rate_hz: int, rig_sensor_timeout: bool, gather: float | None,
               overrun_streak: int | None = None) -> tuple[dict, list[str]]:
    """The benchmark's configuration for ``rate_hz`` and the list of what differs from the rig's."""
    period = 1.0 / rate_hz
    changes = ["bus: udp_multicast 239.74.163.2"]
    sections: dict = {}
    if not rig_sensor_timeout:
        sections["supervisor"] = {"sensor_timeout_s": 0.5}
        changes.append("supervisor.sensor_timeout_s 0.5")
    if gather is not None:
        sections["node"] = {"gather_deadline_fraction": gather}
        changes.append(f"node.gather_deadline_fraction {gather}")
    data = rt.rig_config(period, **sections)
    if overrun_streak is not None:
        data["loop"]["overrun_fault_streak"] = overrun_streak
        changes.append(f"loop.overrun_fault_streak {overrun_streak}")
    if rate_hz != 1000:
        changes.append(f"loop.period_s {period:g}")
    if rate_hz > 1000:
        data["bus"]["bus_load_limit_pct"] = 95.0
        changes.append("bus.bus_load_limit_pct 95")
    return data, changes


def bus_load(data: dict, path: str) -> float:
    from drivers.bus import bus_load_pct
    from runtime.config.tree import load_config
    from runtime.rt.daemon import frame_rates
    from runtime.frames import layout_for

    cfg = load_config(path)
    layout = layout_for(cfg)
    return bus_load_pct(layout, cfg.bus.bitrate, frame_rates(cfg, layout))


def run_rate(rate_hz: int, seconds: float, args, tmp: Path) -> dict:
    data, changes = config_for(rate_hz, args.rig_sensor_timeout, args.gather, args.overrun_streak)
    path = rt.write_yaml(data, tmp / f"bench-{rate_hz}hz.yaml")
    plant_pre, ctl_pre = rt.placement()
    plant = plant_pre + rt.cli() + ["plant", "--config", path, "--json"]
    control = ctl_pre + rt.cli() + ["control", "--config", path, "--duration-s", str(seconds),
                                    "--auto-enable", "--json"]
    print(f"  {rate_hz} Hz: {seconds:g} s ...", file=sys.stderr, flush=True)
    out = rt.run_pair(plant, control, timeout_s=seconds * 2 + 30)
    c, p = out["control"], out["plant"]
    result = {"rate_hz": rate_hz, "seconds": seconds, "config_changes": changes,
              "bus_load_pct": bus_load(data, path), "control_rc": c["returncode"],
              "plant_rc": p["returncode"], "placement": {"plant": plant_pre, "control": ctl_pre}}
    try:
        result["summary"] = json.loads(c["stdout"])
    except ValueError:
        result["error"] = f"no controller summary (rc {c['returncode']}): {c['stderr'][-2000:]}"
    try:
        result["plant_summary"] = json.loads(p["stdout"])
    except ValueError:
        result["plant_summary"] = None
    result["control_stderr_tail"] = c["stderr"][-3000:]
    return result


def f(v, digits: int = 1) -> str:
    if v is None:
        return "-"
    if isinstance(v, int):
        return str(v)
    return f"{v:.{digits}f}"


def m(v) -> str:
    """Metres."""
    return "-" if v is None else f"{v:.2e}"


def quad(h: dict) -> str:
    return " / ".join(f(h[k]) for k in ("p50", "p99", "p99_9", "max"))


def table(results: list[dict]) -> str:
    cols = [f"{r['rate_hz'] / 1000:g} kHz ({r['seconds']:g} s)" for r in results]
    rows: list[tuple[str, list[str]]] = []

    def add(name, fn):
        vals = []
        for r in results:
            s = r.get("summary")
            try:
                vals.append(fn(r, s) if s else "(no summary)")
            except (KeyError, TypeError, ZeroDivisionError) as exc:
                vals.append(f"? {exc}")
        rows.append((name, vals))

    add("exit codes control / plant", lambda r, s: f"{r['control_rc']} / {r['plant_rc']}")
    add("state, fault at exit", lambda r, s: f"{s['state']}, {s['fault']} ({s['faults_latched']} latched)")
    add("cycles (armed)", lambda r, s: f"{s['cycles']} ({s['armed_cycles']})")
    add("wake lateness p50/p99/p99.9/max", lambda r, s: quad(s["loop"]["wake_latency_us"]))
    add("sched latency (slept, no stall) p50/p99/p99.9/max", lambda r, s: quad(s["loop"]["sched_latency_us"]))
    add("period jitter p50/p99/p99.9/max", lambda r, s: quad(s["loop"]["period_jitter_us"]))
    add("period jitter w/o stalls p50/p99/p99.9/max", lambda r, s: quad(s["loop"]["period_jitter_clean_us"]))
    add("missed deadlines own / machine stall", lambda r, s: f"{s['loop']['missed_own']} / {s['loop']['missed_stall']}")
    add("overruns own / stall", lambda r, s: f"{s['loop']['overruns_own']} / {s['loop']['overruns_stall']}")
    add("stall events, longest stall", lambda r, s: f"{s['loop']['stall_events']}, {f(s['loop']['longest_stall_us'])}")
    add("loop thread CPU %", lambda r, s: f(s["loop"]["cpu_pct"]))
    add("compute p50/p99/p99.9/max", lambda r, s: quad(s["loop"]["compute_us"]))
    add("sensor in -> command out p50/p99 (p99.9/max)",
        lambda r, s: (f"{f(s['latency_in_out_us']['p50'])} / {f(s['latency_in_out_us']['p99'])} "
                      f"({f(s['latency_in_out_us']['p99_9'])} / {f(s['latency_in_out_us']['max'])})"))
    add("frames lost / rejected", lambda r, s: f"{s['frames_lost']} / {s['frames_rejected']}")
    add("cycles without both sensor frames",
        lambda r, s: f"{s['cycles_missing_sensor_frames']} ({100 * s['cycles_missing_sensor_frames'] / s['cycles']:.2f} %)")
    add("tracking error max / RMS (m)",
        lambda r, s: f"{m(s['tracking_error_max_m'])} / {m(s['tracking_error_rms_m'])}")
    add("plant: commands lost, failsafe events",
        lambda r, s: (f"{r['plant_summary']['commands_lost']}, {r['plant_summary']['failsafe_events']}"
                      if r.get("plant_summary") else "-"))
    add("worst-case bus load at 1 Mbit/s", lambda r, s: f"{r['bus_load_pct']:.1f} %")
    add("config vs emulated-rig.yaml", lambda r, s: "; ".join(r["config_changes"]))
    lines = ["| metric (µs unless noted) | " + " | ".join(cols) + " |",
             "|---|" + "---|" * len(cols)]
    lines += [f"| {name} | " + " | ".join(vals) + " |" for name, vals in rows]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="controller run per rate (default 60)")
    ap.add_argument("--rates", type=int, nargs="+", default=[1000, 2000])
    ap.add_argument("--rig-sensor-timeout", action="store_true", help="keep the rig's 5 ms sensor timeout")
    ap.add_argument("--gather", type=float, default=None, help="override node.gather_deadline_fraction")
    ap.add_argument("--overrun-streak", type=int, default=None,
                    help="override loop.overrun_fault_streak (e.g. 100000: stay armed through overruns)")
    ap.add_argument("--json", action="store_true", help="print the results as JSON instead of the table")
    ap.add_argument("--out", default=None, help="also write results.json here")
    ap.add_argument("--render", default=None, metavar="RESULTS_JSON",
                    help="print the table of an earlier --out results.json (runs nothing)")
    args = ap.parse_args(argv)
    if args.render:
        print(table(json.loads(Path(args.render).read_text())))
        return 0

    sys.path.insert(0, str(rt.REPO / "tests"))
    from netns import netns_available

    ok, why = netns_available()
    if not ok:
        print(f"bench_rt: cannot run: {why} (udp_multicast only inside a private namespace)", file=sys.stderr)
        return 2
    results = []
    with tempfile.TemporaryDirectory(prefix="bench_rt-") as tmp:
        for rate in args.rates:
            results.append(run_rate(rate, args.seconds, args, Path(tmp)))
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        (Path(args.out) / "results.json").write_text(json.dumps(results, indent=2))
    if args.json:
        json.dump(results, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    print(f"bench_rt {datetime.datetime.now().isoformat(timespec='seconds')}, {platform.node()}, "
          f"{platform.release()}, Python {platform.python_version()}, "
          f"placement plant {' '.join(results[0]['placement']['plant']) or '-'} / "
          f"control {' '.join(results[0]['placement']['control']) or '-'}")
    print()
    print(table(results))
    for r in results:
        if r.get("error"):
            print(f"\n{r['rate_hz']} Hz: {r['error']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

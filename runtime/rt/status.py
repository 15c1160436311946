"""`arcnn-hil status`: a live view of a running controller from its CONTROLLER_STATUS frames.

Listens on the configured bus (it sends nothing) for the controller's
heartbeat, ``CONTROLLER_STATUS`` (10 Hz by default), and the emulator's,
``EMULATOR_STATUS``, when there is one.  Each heartbeat carries the state,
the latched fault, the cycle counter, the period-jitter p99 and the largest
|tracking error| since the previous heartbeat; from the receipt times and
the cycle counter this view derives the cycle rate.

On a terminal the view is redrawn in place four times a second; with
``--json`` (or when stdout is not a terminal) it prints one JSON object a
second instead, keys::

    t_s, controller_seen, age_s, state, fault, fault_code, cycle_counter,
    cycle_rate_hz, jitter_p99_us, tracking_error_m, tracking_error_max_m,
    heartbeats, e2e_rejected, emulator (null, or {state, command_age_ms, age_s})

``tracking_error_max_m`` and ``cycle_rate_hz`` are over the last second
(``--window-s``); ``tracking_error_m`` is the last heartbeat's figure.  A
heartbeat older than three periods makes the view say the controller is
silent.  Exit code 0, or 4 (EXIT_CHECK) when ``--duration-s`` ended without
a single valid heartbeat; 3 when the bus cannot be opened.
"""
from __future__ import annotations

import logging
import math
import sys
import time
from collections import deque

from drivers import BusLoadError, BusOpenError
from drivers.bus import open_link
from drivers.e2e import E2EChecker, is_accepted
from runtime.app import EXIT_BUS, EXIT_CHECK, EXIT_OK, load
from runtime.control.supervisor import Fault, State
from runtime.frames import layout_for
from runtime.record import jsonsafe
from runtime.rt import signals

log = logging.getLogger("arcnn-hil")

EMULATOR_STATES = ("RUNNING", "VALVE_FAILSAFE", "FAULT")
SCHEMA = "arcnn-hil.status/1"


def _name(enum, code: int) -> str:
    try:
        return enum(code).name
    except ValueError:
        return f"UNKNOWN({code})"


class StatusView:
    """Heartbeats in (:meth:`offer`), a plain-data view out (:meth:`snapshot`)."""

    def __init__(self, layout, e2e=None, window_s: float = 1.0):
        self.cst = layout["controller_status"]
        self.est = layout["emulator_status"]
        self.cst_check = E2EChecker.for_codec(self.cst, e2e)
        self.est_check = E2EChecker.for_codec(self.est, e2e)
        self.rx_ids = frozenset((self.cst.can_id, self.est.can_id))
        self.status_period_s = self.cst.period_s
        self.window_ns = int(window_s * 1e9)
        self.history: deque = deque()  # (t_rx_ns, cycle_counter, tracking_error_m)
        self.last = None  # decoded values of the newest accepted heartbeat
        self.last_rx_ns = None
        self.heartbeats = 0
        self.rejected = 0
        self.emulator = None
        self.emulator_rx_ns = None

    def offer(self, can_id: int, data: bytes, t_rx_ns: int) -> None:
        if can_id == self.cst.can_id:
            if not is_accepted(self.cst_check.check(data, t_rx_ns)):
                self.rejected += 1
                return
            values = self.cst.decode(data)
            self.last = values
            self.last_rx_ns = t_rx_ns
            self.heartbeats += 1
            self.history.append((t_rx_ns, int(values[2]), values[4]))
        elif can_id == self.est.can_id:
            if not is_accepted(self.est_check.check(data, t_rx_ns)):
                self.rejected += 1
                return
            self.emulator = self.est.decode(data)
            self.emulator_rx_ns = t_rx_ns

    def snapshot(self, now_ns: int, t0_ns: int = 0) -> dict:
        """The view at ``now_ns`` (same clock as the receipt stamps)."""
        hist = self.history
        while hist and now_ns - hist[0][0] > self.window_ns:
            hist.popleft()
        out = {"schema": SCHEMA, "t_s": round((now_ns - t0_ns) * 1e-9, 3), "controller_seen": self.last is not None,
               "age_s": None, "silent": True, "state": None, "fault": None, "fault_code": None,
               "cycle_counter": None, "cycle_rate_hz": None, "jitter_p99_us": None, "tracking_error_m": None,
               "tracking_error_max_m": None, "heartbeats": self.heartbeats, "e2e_rejected": self.rejected,
               "emulator": None}
        if self.last is not None:
            state, fault, counter, jitter, err = self.last
            age = (now_ns - self.last_rx_ns) * 1e-9
            out.update(age_s=round(age, 3), silent=age > 3 * self.status_period_s,
                       state=_name(State, int(state)), fault=_name(Fault, int(fault)), fault_code=int(fault),
                       cycle_counter=int(counter), jitter_p99_us=int(jitter), tracking_error_m=round(err, 6))
            if hist:  # (the frame's resolution is 1 µm: rounded to it, no float noise)
                out["tracking_error_max_m"] = round(max(h[2] for h in hist), 6)
            if len(hist) >= 2:
                # The counter wraps at 65536: sum the steps, each taken modulo.
                cycles = sum((b[1] - a[1]) % 65536 for a, b in zip(hist, list(hist)[1:]))
                dt = (hist[-1][0] - hist[0][0]) * 1e-9
                out["cycle_rate_hz"] = round(cycles / dt, 1) if dt > 0 else None
        if self.emulator is not None:
            st, age_ms, _ = self.emulator
            out["emulator"] = {"state": EMULATOR_STATES[int(st)] if int(st) < 3 else f"UNKNOWN({int(st)})",
                               "command_age_ms": age_ms, "age_s": round((now_ns - self.emulator_rx_ns) * 1e-9, 3)}
        return out


def _fmt(x, spec: str, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return f"{format(x, spec)}{unit}"


def format_view(snap: dict, where: str) -> list[str]:
    """The terminal lines of one snapshot."""
    lines = [f"arcnn-hil status — {where}   t = {snap['t_s']:.1f} s"]
    if not snap["controller_seen"]:
        lines.append("controller: no CONTROLLER_STATUS heard yet")
    else:
        silent = "  SILENT" if snap["silent"] else ""
        lines.append(f"controller: {snap['state']:<12s} fault {snap['fault']} ({snap['fault_code']})"
                     f"   last heartbeat {snap['age_s']:.2f} s ago{silent}")
        lines.append(f"cycle rate: {_fmt(snap['cycle_rate_hz'], '.1f', ' Hz'):>12s}   "
                     f"jitter p99: {_fmt(snap['jitter_p99_us'], '.0f', ' µs'):>8s}")
        lines.append(f"|e| max 1 s: {_fmt(snap['tracking_error_max_m'], '.3e', ' m'):>12s}   "
                     f"last heartbeat: {_fmt(snap['tracking_error_m'], '.3e', ' m')}")
        lines.append(f"heartbeats {snap['heartbeats']}, E2E rejected {snap['e2e_rejected']}")
    emu = snap["emulator"]
    lines.append("emulator:   —" if emu is None else
                 f"emulator:   {emu['state']:<14s} command age {emu['command_age_ms']:.0f} ms")
    return lines


def watch(link, view: StatusView, *, duration_s: float | None, as_json: bool, out=None,
          clock_ns=time.monotonic_ns, refresh_s: float = 0.25, json_every_s: float = 1.0,
          where: str = "", should_stop=None) -> dict | None:
    """Read heartbeats until ``duration_s`` (or ``should_stop()``); returns the last snapshot."""
    out = out or sys.stdout
    t0 = clock_ns()
    end = t0 + int(duration_s * 1e9) if duration_s else None
    every_ns = int((json_every_s if as_json else refresh_s) * 1e9)
    next_ns = t0 + every_ns
    drawn = 0
    while True:
        now = clock_ns()
        if end is not None and now >= end:
            break
        if should_stop is not None and should_stop():
            break
        wait = min(next_ns, end if end is not None else next_ns) - now
        frame = link.recv(max(0.0, wait * 1e-9))
        if frame is not None:
            view.offer(*frame)
            link.drain(view.offer, 256)
        now = clock_ns()
        if now < next_ns:
            continue
        next_ns += every_ns * max(1, (now - next_ns) // every_ns + 1)
        snap = view.snapshot(now, t0)
        if as_json:
            out.write(jsonsafe.dumps(snap) + "\n")  # valid JSON: a non-finite figure is null
        else:
            lines = format_view(snap, where)
            # Back to the first line of the previous view, then redraw and clear the rest.
            prefix = f"\x1b[{drawn}F" if drawn else ""
            out.write(prefix + "".join(f"\x1b[2K{line}\n" for line in lines))
            drawn = len(lines)
        out.flush()
    return view.snapshot(clock_ns(), t0)


def cmd_status(args) -> int:
    from runtime.rt.daemon import setup_logging

    setup_logging(args.verbose)
    cfg = load(args)
    layout = layout_for(cfg)
    view = StatusView(layout, cfg.e2e, window_s=args.window_s)
    try:
        link = open_link(cfg.bus, rx_ids=view.rx_ids)
    except (BusOpenError, BusLoadError) as exc:
        log.error("%s", exc)
        return EXIT_BUS
    as_json = args.json or not sys.stdout.isatty()
    where = f"{cfg.bus.interface}:{cfg.bus.channel}"
    stop = []
    signals.install(lambda: stop.append(True))  # SIGTERM/SIGINT/SIGHUP end the view: exit 0
    try:
        watch(link, view, duration_s=args.duration_s, as_json=as_json, where=where, should_stop=lambda: bool(stop))
    except KeyboardInterrupt:
        pass  # Ctrl-C is how a terminal view ends
    finally:
        link.close()
    if view.heartbeats == 0:
        log.warning("no valid CONTROLLER_STATUS heard on %s (ID 0x%x)", where, view.cst.can_id)
        return EXIT_CHECK if args.duration_s else EXIT_OK
    return EXIT_OK

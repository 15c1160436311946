"""The real-time daemon: `arcnn-hil control`, `arcnn-hil plant` and `arcnn-hil run`.

:class:`ControlLoop` is the rig's controller process: a :class:`~runtime.timing.Pacer`
on CLOCK_MONOTONIC with absolute deadlines drives one
:meth:`~runtime.node.ControllerNode.cycle` per period.  Around it:

- real-time set-up at start (SCHED_FIFO, affinity, mlockall, gc.freeze), each
  item logged as granted or refused, and the collector off while the loop runs;
- a housekeeping thread (never the loop) that logs loop statistics at 1 Hz,
  publishes the period jitter p99 on the status frame, sends ``STATUS=`` and
  feeds the systemd watchdog only while the loop advances and is healthy;
- signals: SIGTERM/SIGINT → safe command, ``STOPPING=1``, exit 0 (the loop
  notices within one period); SIGUSR1 → fault reset request; SIGUSR2 →
  enable (arm) request.

``READY=1`` is sent once the bus is open and the supervisor has seen
valid, fresh sensor data (state READY or ARMED).

Exit codes are runtime.cli's: 0 stopped by a signal or end of ``--duration-s``
(1 with ``--fail-on-fault`` if a fault latched), 2 configuration, 3 bus.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import signal
import sys
import threading
import time

from drivers import BusLoadError, BusOpenError
from drivers.bus import check_bus_load, open_link
from runtime.node import ControllerNode, PeerWaiter, RealTimeWaiter
from runtime.rtsetup import apply_realtime, format_items, realtime_section
from runtime.sdnotify import Notifier, WatchdogFeeder
from runtime.sim import ControlSide
from runtime.supervisor import Fault, State, Supervisor
from runtime.timing import (FAULT_OVERRUN_STREAK, FAULT_STALL, Histogram, Housekeeping, Pacer, Throttle,
                            loop_warnings)
from runtime.wiring import build_emulator, controller_rx_ids, emulator_rx_ids, layout_for

log = logging.getLogger("arcnn-hil")

# Schema of the JSON summary printed at exit; other tools read it, only ever add keys.
SUMMARY_SCHEMA = "arcnn-hil.control-summary/1"


def plant_loop_config(cfg):
    """Real-time set-up of the emulator process: the loop's, one priority below the
    controller's, so a plant sharing the controller's machine never pre-empts it."""
    prio = max(0, cfg.loop.rt_priority - 10) if cfg.loop.rt_priority else 0
    return dataclasses.replace(cfg.loop, rt_priority=prio, cpu_affinity=cfg.emulator.cpu_affinity)


def frame_rates(cfg, layout) -> dict[str, float]:
    """Frames per second on the bus for this configuration (for the bus-load check)."""
    rate = 1.0 / cfg.loop.period_s
    rates = {name: 1.0 / layout[name].period_s for name in ("controller_status", "emulator_status")}
    rates.update({"position": rate, "pressure": rate, "valve": rate})
    if cfg.node.sync_master:
        rates["sync"] = rate
    return rates


class ControlLoop:
    """The controller node under a pacer, a supervisor and a housekeeping thread."""

    def __init__(self, cfg, controller_name: str, link, layout, clock=None, notifier=None, peers=()):
        self.cfg = cfg
        self.link = link
        self.control = ControlSide(cfg, controller_name)
        self.supervisor = Supervisor(cfg.supervisor, cfg.loop.period_s)
        self.pacer = Pacer.from_config(cfg.loop, clock)
        self.clock = self.pacer.clock
        # Peers sharing this thread (`run`) answer inside the wait; otherwise block on the link.
        self.waiter = (PeerWaiter(peers, self.clock.now_ns, block=True) if peers
                       else RealTimeWaiter(self.clock.now_ns))
        self.node = ControllerNode(self.control, link, layout, cfg.node, cfg.loop.period_s,
                                   self.supervisor, self.waiter, e2e=cfg.e2e,
                                   safe_command_v=cfg.supervisor.safe_command_v)
        self.notifier = notifier or Notifier.from_env(unset=True)
        self.feeder = WatchdogFeeder(self.notifier)
        self.latency = Histogram()  # sensor frame in → command frame out
        self.stop_requested = False
        self.ready_sent = False
        self.armed_cycles = 0
        self.err_max = 0.0
        self.err_sq = 0.0
        self.last_logged_fault = Fault.NONE
        self.throttle = Throttle(cfg.loop.warn_interval_s)
        self.prev_loop_summary = None

    # -- signals and requests (any thread; the loop reads flags) -----------------------
    def request_stop(self, *_):
        self.stop_requested = True

    def install_signals(self) -> None:
        signal.signal(signal.SIGTERM, self.request_stop)
        signal.signal(signal.SIGINT, self.request_stop)
        signal.signal(signal.SIGUSR1, lambda *_: self.supervisor.request_reset())
        signal.signal(signal.SIGUSR2, lambda *_: self.supervisor.request_enable(True))

    # -- housekeeping thread ---------------------------------------------------------
    def summary(self) -> dict:
        loop = self.pacer.stats.summary()
        sup, node, s = self.supervisor, self.node, self.node.sensors
        snap = self.latency.snapshot().stats_us()
        return {
            "schema": SUMMARY_SCHEMA,
            "state": State(sup.state).name,
            "fault": Fault(sup.fault).name,
            "faults_latched": sup.faults_latched,
            "cycles": node.cycles,
            "armed_cycles": self.armed_cycles,
            "tracking_error_max_m": self.err_max,
            "tracking_error_rms_m": math.sqrt(self.err_sq / self.armed_cycles) if self.armed_cycles else None,
            "frames_lost": s.lost_frames(),
            "frames_rejected": s.rejected,
            "cycles_missing_sensor_frames": node.missing_frames,
            "tx_failures": node.tx.failures,
            "latency_in_out_us": snap,
            "loop": loop,
        }

    def watchdog_view(self) -> dict:
        """What every housekeeping tick needs: cheap, so the GIL is back at once."""
        return {"cycle": self.pacer.cycle, "healthy": self.pacer.healthy}

    def housekeeping_tick(self, view: dict) -> None:
        # The watchdog watches the loop, not the rig: a latched input fault with
        # the valve safe is a healthy daemon; a stalled or overrunning loop is not.
        self.feeder.maybe_kick(view["cycle"], healthy=view["healthy"])
        fault = self.supervisor.fault
        if fault != self.last_logged_fault:
            if fault:
                log.error("FAULT latched: %s (code %d); valve at safe command; send SIGUSR1 to reset",
                          Fault(fault).name, int(fault))
            self.last_logged_fault = fault
        # The full summary holds the GIL for about half a millisecond, during
        # which the loop thread can wait up to a switch interval for it: once a
        # second, not on every watchdog tick.
        if self.housekeeping.ticks % self.ticks_per_log:
            return
        summary = self.summary()
        loop, lat = summary["loop"], summary["latency_in_out_us"]
        self.node.timing_us = int(loop["period_jitter_us"]["p99"] or 0)
        for key, message in loop_warnings(self.prev_loop_summary, loop):
            if self.throttle.allow(key):
                log.warning("%s", message)
        self.prev_loop_summary = loop
        self.notifier.status(f"{summary['state']} fault={summary['fault']} cycles={summary['cycles']} "
                             f"missed own/stall={loop['missed_own']}/{loop['missed_stall']}")
        log.info("loop: state=%s cycles=%d jitter p99=%s us max=%s us, missed own=%d stall=%d, "
                 "in->out p50=%s p99=%s us, lost frames=%d, |e|max=%.3g m",
                 summary["state"], summary["cycles"], loop["period_jitter_us"]["p99"],
                 loop["period_jitter_us"]["max"], loop["missed_own"], loop["missed_stall"],
                 lat["p50"], lat["p99"], summary["frames_lost"], summary["tracking_error_max_m"])

    # -- the loop --------------------------------------------------------------------
    def run(self, duration_s: float | None = None) -> dict:
        """Run until a stop request (or ``duration_s``); returns the summary."""
        for item in apply_realtime(self.cfg.loop):
            (log.info if item.granted or not item.requested else log.warning)("realtime: %s", format_items([item]))
        self.housekeeping = Housekeeping(self.watchdog_view, self.housekeeping_tick,
                                         self.feeder.recommended_interval_s(0.25))
        self.ticks_per_log = max(1, int(round(1.0 / self.housekeeping.interval_s)))
        self.housekeeping.start()
        pacer, node, sup = self.pacer, self.node, self.supervisor
        now_ns = self.clock.now_ns
        max_cycles = int(round(duration_s / self.cfg.loop.period_s)) if duration_s else -1
        latency = self.latency
        try:
            with realtime_section():
                pacer.start()
                t0 = pacer.next_deadline_ns
                period_ns = pacer.period_ns
                node.start(t0)
                while not self.stop_requested and pacer.cycle != max_cycles:
                    pacer.wait()
                    f = pacer.fault
                    node.loop_fault = (Fault.OVERRUN_STREAK if f & FAULT_OVERRUN_STREAK else
                                       Fault.LOOP_STALL if f & FAULT_STALL else Fault.NONE)
                    pos_seq, prs_seq = node.sensors.position_seq, node.sensors.pressure_seq
                    was_armed = sup.armed
                    # Cycles are numbered by deadline, so SYNC counts periods, missed ones too.
                    node.cycle((pacer.deadline_ns - t0) // period_ns, pacer.deadline_ns)
                    s = node.sensors
                    if s.position_seq != pos_seq and s.pressure_seq != prs_seq:
                        latency.record(now_ns() - max(s.position_rx_ns, s.pressure_rx_ns))
                    if was_armed or sup.armed:  # the cycle that trips a fault counts too
                        self.armed_cycles += 1
                        e = abs(node.tracking_error_m)
                        self.err_sq += e * e
                        if e > self.err_max:
                            self.err_max = e
                    if not self.ready_sent and sup.state in (State.READY, State.ARMED):
                        self.ready_sent = True
                        self.notifier.ready("sensor data valid")
                    pacer.end_cycle()
        finally:
            node.send_safe()
            sup.stop()
            node.send_status()
            self.notifier.stopping()
            self.housekeeping.stop()
        return self.summary()


def _open(cfg, rx_ids):
    layout = layout_for(cfg)
    load = check_bus_load(layout, cfg.bus, frame_rates(cfg, layout))
    log.info("bus %s:%s at %d bit/s, load %.1f %% (limit %.0f %%)", cfg.bus.interface, cfg.bus.channel,
             cfg.bus.bitrate, load, cfg.bus.bus_load_limit_pct)
    return layout, open_link(cfg.bus, rx_ids=rx_ids(layout))


def _setup_logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def _with_overrides(cfg, args):
    if getattr(args, "auto_enable", False):
        cfg = dataclasses.replace(cfg, supervisor=dataclasses.replace(cfg.supervisor, auto_enable=True))
    return cfg


def _print_summary(summary: dict, as_json: bool) -> None:
    if as_json:
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
        sys.stdout.flush()
        return
    loop, lat = summary["loop"], summary["latency_in_out_us"]
    print(f"state {summary['state']}, fault {summary['fault']}, {summary['cycles']} cycles "
          f"({summary['armed_cycles']} armed)")
    if summary["armed_cycles"]:
        print(f"tracking error while armed: max {summary['tracking_error_max_m']:.3e} m, "
              f"RMS {summary['tracking_error_rms_m']:.3e} m")
    print(f"frames lost {summary['frames_lost']}, rejected {summary['frames_rejected']}, "
          f"cycles without both sensor frames {summary['cycles_missing_sensor_frames']}")
    pj = loop["period_jitter_us"]
    print(f"period jitter p50/p99/p99.9/max {pj['p50']}/{pj['p99']}/{pj['p99_9']}/{pj['max']} us; "
          f"missed deadlines own {loop['missed_own']}, machine stall {loop['missed_stall']}")
    print(f"sensor in -> command out p50/p99 {lat['p50']}/{lat['p99']} us; CPU {loop['cpu_pct']} %")


def cmd_control(args) -> int:
    from runtime.cli import EXIT_BUS, EXIT_FAULT, EXIT_OK, _load

    _setup_logging(args.verbose)
    cfg = _with_overrides(_load(args), args)
    try:
        layout, link = _open(cfg, controller_rx_ids)
    except (BusOpenError, BusLoadError) as exc:
        log.error("%s", exc)
        return EXIT_BUS
    loop = ControlLoop(cfg, args.controller, link, layout)
    loop.install_signals()
    try:
        summary = loop.run(args.duration_s)
    finally:
        link.close()
    log.info("stopped: %s, fault %s", summary["state"], summary["fault"])
    _print_summary(summary, args.json)
    logging.shutdown()
    return EXIT_FAULT if args.fail_on_fault and summary["faults_latched"] else EXIT_OK


def cmd_plant(args) -> int:
    from plant_emulator.node import run_realtime
    from runtime.cli import EXIT_BUS, EXIT_OK, _load

    _setup_logging(args.verbose)
    cfg = _load(args)
    if args.case is not None:
        cfg = dataclasses.replace(cfg, emulator=dataclasses.replace(cfg.emulator, case=args.case))
    try:
        layout, link = _open(cfg, emulator_rx_ids)
    except (BusOpenError, BusLoadError) as exc:
        log.error("%s", exc)
        return EXIT_BUS
    node = build_emulator(cfg, cfg.emulator.case, link, layout)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    deadline = time.monotonic() + args.duration_s if args.duration_s else None
    notifier = Notifier.from_env(unset=True)
    notifier.ready(f"emulating case {cfg.emulator.case}, {cfg.emulator.mode} mode")
    log.info("emulator: case %d, %s mode, command timeout %.0f ms", cfg.emulator.case, cfg.emulator.mode,
             cfg.emulator.command_timeout_s * 1e3)
    for item in apply_realtime(plant_loop_config(cfg)):
        (log.info if item.granted or not item.requested else log.warning)("realtime: %s", format_items([item]))
    try:
        with realtime_section():
            run_realtime(node, lambda: stop.is_set() or (deadline is not None and time.monotonic() > deadline))
    finally:
        notifier.stopping()
        link.close()
    summary = {"schema": "arcnn-hil.plant-summary/1", "samples": node.samples,
               "commands_accepted": node.commands.seq, "commands_rejected": node.commands.rejected,
               "commands_lost": node.commands.check.lost, "failsafe_events": node.failsafe_events,
               "state": ["RUNNING", "VALVE_FAILSAFE", "FAULT"][node.state]}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        log.info("emulator stopped: %s", summary)
    return EXIT_OK


def cmd_run(args) -> int:
    """Both nodes in one process on the in-process bus: an emulated rig without kernel support."""
    from runtime.cli import EXIT_FAULT, EXIT_OK, _load

    _setup_logging(args.verbose)
    cfg = _load(args)
    channel = f"arcnn-run-{os.getpid()}"
    bus = dataclasses.replace(cfg.bus, interface="virtual", channel=channel, kwargs={})
    cfg = dataclasses.replace(cfg, bus=bus)
    cfg = dataclasses.replace(cfg, supervisor=dataclasses.replace(cfg.supervisor, auto_enable=True))
    case = args.case or cfg.emulator.case
    layout = layout_for(cfg)
    load = check_bus_load(layout, bus, frame_rates(cfg, layout))
    log.info("in-process bus %s, load %.1f %% of %d bit/s (limit %.0f %%)", channel, load, bus.bitrate,
             bus.bus_load_limit_pct)
    emu_link = open_link(bus, rx_ids=emulator_rx_ids(layout))
    emulator = build_emulator(cfg, case, emu_link, layout)
    ctrl_link = open_link(bus, rx_ids=controller_rx_ids(layout))
    # Both nodes in the loop thread: the emulator handles its frames while the
    # controller waits for sensor data, so no thread wake-up (200-450 µs on a
    # VM whose idle vCPU halts) sits between SYNC and the sensor frames.
    loop = ControlLoop(cfg, args.controller, ctrl_link, layout, peers=[emulator])
    loop.install_signals()
    try:
        summary = loop.run(args.duration_s)
    finally:
        ctrl_link.close()
        emu_link.close()
    summary["case"] = case
    summary["controller"] = args.controller
    _print_summary(summary, args.json)
    return EXIT_FAULT if args.fail_on_fault and summary["faults_latched"] else EXIT_OK


def register(sub) -> None:
    from runtime.cli import add_set_argument

    def common(sp, controller=True):
        sp.add_argument("--config", "-c", default=None, help="YAML configuration")
        add_set_argument(sp)
        sp.add_argument("--duration-s", type=float, default=None, help="stop after this long (default: run)")
        sp.add_argument("--json", action="store_true", help="print the summary at exit as JSON")
        sp.add_argument("--verbose", "-v", action="store_true")
        if controller:
            sp.add_argument("--controller", default="arcnn", choices=("arcnn", "arc", "pid"))
            sp.add_argument("--fail-on-fault", action="store_true", help="exit 1 if any fault latched")
        return sp

    c = common(sub.add_parser("control", help="the controller daemon on the configured bus"))
    c.add_argument("--auto-enable", action="store_true", help="arm as soon as inputs are valid")
    c.set_defaults(func=cmd_control)
    p = common(sub.add_parser("plant", help="the plant emulator node on the configured bus"), controller=False)
    p.add_argument("--case", type=int, choices=(1, 2, 3, 4), default=None)
    p.set_defaults(func=cmd_plant)
    r = common(sub.add_parser("run", help="emulator and controller in one process, in-process bus, real time"))
    r.add_argument("--case", type=int, choices=(1, 2, 3, 4), default=None)
    r.set_defaults(func=cmd_run)

"""The real-time controller daemon: `arcnn-hil control` (and the loop `arcnn-hil run` reuses).

:class:`ControlLoop` is the rig's controller process: a :class:`~runtime.rt.pacer.Pacer`
on CLOCK_MONOTONIC with absolute deadlines drives one
:meth:`~runtime.node.ControllerNode.cycle` per period.  Around it:

- real-time set-up at start (SCHED_FIFO, affinity, mlockall, gc.freeze), each
  item logged as granted or refused, and the collector off while the loop runs;
- a housekeeping thread (never the loop) that logs loop statistics at 1 Hz,
  publishes the period jitter p99 on the status frame, sends ``STATUS=`` and
  feeds the systemd watchdog only while the loop advances and is healthy;
- signals: SIGTERM/SIGINT/SIGHUP → safe command, ``STOPPING=1``, exit 0 (the
  loop notices within one period; one during start-up stops the loop before
  its first cycle, :mod:`runtime.rt.signals`); SIGUSR1 → fault reset
  request; SIGUSR2 → enable (arm) request.

``READY=1`` is sent once the bus is open and the supervisor has seen
valid, fresh sensor data (state READY or ARMED).

Exit codes are runtime.app's: 0 stopped by a signal or end of ``--duration-s``
(1 with ``--fail-on-fault`` if a fault latched), 2 configuration, 3 bus.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import sys

from drivers import BusLoadError, BusOpenError
from drivers.bus import check_bus_load, open_link
from runtime.app import EXIT_BUS, EXIT_FAULT, EXIT_OK, load
from runtime.control.fuse import fused_step_held
from runtime.control.supervisor import Fault, State, Supervisor
from runtime.frames import controller_rx_ids, frame_rates, layout_for
from runtime.node.control_side import ControlSide
from runtime.node.controller_node import ControllerNode, PeerWaiter, RealTimeWaiter
from runtime.node.recorder import CycleRecorder, record_columns, significant_bits
from runtime.record import jsonsafe
from runtime.rt.histogram import Histogram
from runtime.rt.housekeeping import Housekeeping, Throttle, loop_warnings
from runtime.rt.pacer import FAULT_OVERRUN_STREAK, FAULT_STALL, Pacer
from runtime.rt.rtsetup import apply_realtime, format_items, realtime_section
from runtime.rt import signals
from runtime.rt.sdnotify import Notifier, WatchdogFeeder

log = logging.getLogger("arcnn-hil")

# Schema of the JSON summary printed at exit; other tools read it, only ever add keys.
SUMMARY_SCHEMA = "arcnn-hil.control-summary/1"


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
        self.recording = None  # runtime.rt.recording.LoopRecording, see record_to()
        self.cycle_recorder = None

    def record_to(self, recording, truth=None) -> None:
        """Write one signal-log row per cycle into ``recording`` (before :meth:`run`)."""
        self.recording = recording
        self.cycle_recorder = CycleRecorder(self.node, recording, loop=True, truth=truth)

    # -- signals and requests (any thread; the loop reads flags) -----------------------
    def request_stop(self, *_):
        self.stop_requested = True

    def install_signals(self) -> None:
        """SIGTERM/SIGINT/SIGHUP stop (a stop during start-up too: runtime.rt.signals), SIGUSR1 reset, SIGUSR2 arm."""
        for name in signals.dropped_names():
            log.warning("%s during start-up ignored: the loop was not running yet", name)
        signals.install(self.request_stop, self.supervisor.request_reset,
                        lambda: self.supervisor.request_enable(True))
        if self.stop_requested:
            log.info("%s during start-up: stopping with the safe command", signals.stop_signal_name() or "stop")

    # -- housekeeping thread ---------------------------------------------------------
    def summary(self, final: bool = False) -> dict:
        """The daemon's summary; ``final`` (at exit) adds ``controller_fused_step_held``."""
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
            # Steps whose arithmetic raised (the command went NaN: NONFINITE_COMMAND), and the last error.
            "controller_errors": self.control.errors,
            "controller_error": None if self.control.last_error is None else
            f"{type(self.control.last_error).__name__}: {self.control.last_error}",
            "latency_in_out_us": snap,
            "loop": loop,
            # What the node sent (attempts, by frame) and what its link counted.
            "frames_sent": dict(node.tx.counters),
            "link": self.link.stats(),
            **({"recording": self.recording.stats()} if self.recording is not None else {}),
            # At exit only (it walks what the fused step took as given: not for every tick): False if a
            # fixed attribute of the controller was rebound while it ran; None: no fused step.
            **({"controller_fused_step_held": self._fused_step_held()} if final else {}),
        }

    def _fused_step_held(self) -> bool | None:
        held = fused_step_held(self.control.controller)
        if held is False:
            log.error("controller: a fixed attribute changed after its fused step was built: the loop ran "
                      "with the old value (a defect: fixed_attributes promises it never changes)")
        return held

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
                if fault == Fault.NONFINITE_COMMAND and self.control.last_error is not None:
                    log.error("the controller's step raised %s: %s (%d step(s) so far)",
                              type(self.control.last_error).__name__, self.control.last_error, self.control.errors)
            self.last_logged_fault = fault
        # The full summary holds the GIL for about half a millisecond, during
        # which the loop thread can wait up to a switch interval for it: once a
        # second, not on every watchdog tick.
        if self.housekeeping.ticks % self.ticks_per_log:
            return
        summary = self.summary()
        loop, lat = summary["loop"], summary["latency_in_out_us"]
        self.node.timing_us = int(loop["period_jitter_us"]["p99"] or 0)
        if self.recording is not None:
            self.recording.tick(self.summary)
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
        recording, rec = self.recording, self.cycle_recorder
        try:
            with realtime_section():
                pacer.start()
                t0 = pacer.next_deadline_ns
                period_ns = pacer.period_ns
                node.start(t0)
                while not self.stop_requested and pacer.cycle != max_cycles:
                    late = pacer.wait()
                    f = pacer.fault
                    node.loop_fault = (Fault.OVERRUN_STREAK if f & FAULT_OVERRUN_STREAK else
                                       Fault.LOOP_STALL if f & FAULT_STALL else Fault.NONE)
                    pos_seq, prs_seq = node.sensors.position_seq, node.sensors.pressure_seq
                    was_armed = sup.armed
                    if recording is not None:
                        recording.before_cycle(sup)
                    # Cycles are numbered by deadline, so SYNC counts periods, missed ones too.
                    deadline = pacer.deadline_ns
                    k = (deadline - t0) // period_ns
                    node.cycle(k, deadline)
                    s = node.sensors
                    fresh = s.position_seq != pos_seq and s.pressure_seq != prs_seq
                    in_out = -1
                    if fresh:
                        now = now_ns()
                        in_out = now - max(s.position_rx_ns, s.pressure_rx_ns)
                        latency.record(in_out)
                    if rec is not None:
                        wake = deadline - pacer.missed * period_ns + late
                        rec.put(k, deadline, fresh, node.loop_fault, late, now_ns() - wake, in_out)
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
        return self.summary(final=True)


def open_configured(cfg, rx_ids):
    layout = layout_for(cfg)
    load = check_bus_load(layout, cfg.bus, frame_rates(cfg, layout))
    log.info("bus %s:%s at %d bit/s, load %.1f %% (limit %.0f %%)", cfg.bus.interface, cfg.bus.channel,
             cfg.bus.bitrate, load, cfg.bus.bus_load_limit_pct)
    return layout, open_link(cfg.bus, rx_ids=rx_ids(layout))


def setup_logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def _with_overrides(cfg, args):
    if getattr(args, "auto_enable", False):
        cfg = dataclasses.replace(cfg, supervisor=dataclasses.replace(cfg.supervisor, auto_enable=True))
    return cfg


def print_summary(summary: dict, as_json: bool) -> None:
    if as_json:
        jsonsafe.dump(summary, sys.stdout, indent=2)  # valid JSON: a non-finite figure is null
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
    setup_logging(args.verbose)
    cfg = _with_overrides(load(args), args)
    from runtime.rt.recording import check_record_target, open_recording  # numpy: not before it is needed

    check_record_target(cfg, args)
    try:
        layout, link = open_configured(cfg, controller_rx_ids)
    except (BusOpenError, BusLoadError) as exc:
        log.error("%s", exc)
        return EXIT_BUS
    loop = ControlLoop(cfg, args.controller, link, layout)
    recording = None
    summary = None
    try:
        columns, dtypes = record_columns(loop.control.controller, loop=True)
        recording = open_recording(cfg, args, "control", f"control-{args.controller}", columns, dtypes, link=link,
                                   controller=args.controller, significant_bits=significant_bits(columns))
        if recording is not None:
            loop.record_to(recording)
        loop.install_signals()
        summary = loop.run(args.duration_s)
        summary["controller"] = args.controller
        if recording is not None:
            summary["record_path"] = str(recording.path)
    finally:
        link.close()
        if recording is not None:
            recording.close(summary)
    log.info("stopped: %s, fault %s", summary["state"], summary["fault"])
    print_summary(summary, args.json)
    logging.shutdown()
    return EXIT_FAULT if args.fail_on_fault and summary["faults_latched"] else EXIT_OK

"""The controller as a CAN node: one :meth:`ControllerNode.cycle` per period.

Each cycle it sends SYNC (when it is the sync master), gathers this cycle's
sensor frames until a deadline inside the cycle, lets the supervisor decide,
runs the controller (or holds the safe command) and sends the valve command.

The same code runs in lockstep and in real time: how to wait for a frame is
injected (``waiter.recv(link, deadline_ns)``), and so is time (the cycle's
scheduled instant is passed in).  :class:`RealTimeWaiter` blocks on the link
until the deadline; runtime/sim/lockstep.py's waiter lets the emulator node run
instead (:class:`PeerWaiter`).  Nothing here branches on which one it is.
"""
from __future__ import annotations

import time

from runtime.config.sections import ControllerNodeConfig
from runtime.control.supervisor import Fault, State, Supervisor, WindowCount
from runtime.frames import SensorInput, Transmitter


# Module-level aliases for cycle(): an enum class attribute costs ~65 ns a look-up.
_NONE, _BUS_OFF, _BUS_ERROR = Fault.NONE, Fault.BUS_OFF, Fault.BUS_ERROR
_TX_FAILURE_STREAK, _FOREIGN_SENDER = Fault.TX_FAILURE_STREAK, Fault.FOREIGN_SENDER
_ARMED, _FAULT = State.ARMED, State.FAULT


class RealTimeWaiter:
    """Block on the link until a frame arrives or the deadline passes."""

    def __init__(self, clock_ns=time.monotonic_ns):
        self.clock_ns = clock_ns

    def recv(self, link, deadline_ns: int):
        left = deadline_ns - self.clock_ns()
        return link.recv(left * 1e-9 if left > 0 else 0.0)


class PeerWaiter:
    """For nodes sharing one thread: let the peers handle their queued frames, then look again.

    Lockstep uses it with ``block=False`` (simulated time: never wait for
    real).  ``arcnn-hil run`` uses it with ``block=True`` and the real clock:
    both nodes in the loop thread, so no thread wake-up sits between SYNC and
    the sensor frames, and whatever a peer could not answer is waited for
    until the deadline as a real bus would.
    """

    def __init__(self, peers=(), clock_ns=time.monotonic_ns, block: bool = False):
        self.peers = list(peers)
        self.clock_ns = clock_ns
        self.block = block

    def recv(self, link, deadline_ns: int):
        frame = link.recv(0.0)
        if frame is not None:
            return frame
        clock_ns = self.clock_ns
        for peer in self.peers:
            peer.service(clock_ns())
            peer.poll()
        if self.block:
            left = deadline_ns - self.clock_ns()
            return link.recv(left * 1e-9 if left > 0 else 0.0)
        return link.recv(0.0)


class ControllerNode:
    """One controller on one link; real-time safe on :meth:`cycle`."""

    def __init__(self, control_side, link, layout, cfg: ControllerNodeConfig, period_s: float,
                 supervisor: Supervisor, waiter, e2e=None, safe_command_v: float = 0.0):
        self.control = control_side
        self.link = link
        self.cfg = cfg
        self.period_ns = int(round(period_s * 1e9))
        self.gather_ns = int(self.period_ns * cfg.gather_deadline_fraction)
        self.gather_cap_ns = int(self.period_ns * max(cfg.gather_cap_fraction, cfg.gather_deadline_fraction))
        self.supervisor = supervisor
        self.waiter = waiter
        self.sensors = SensorInput(layout, e2e, period_s)
        self.rx_ids = self.sensors.rx_ids
        self.tx = Transmitter(link, layout, ("sync", "valve", "controller_status"))
        # Looked up once for cycle(): the two senders of every cycle, and a setting that never changes.
        self._send_sync = self.tx.sender("sync")
        self._send_valve = self.tx.sender("valve")
        self._sync_master = cfg.sync_master
        self.status_every = max(1, int(round(cfg.status_period_s / period_s)))
        self.safe_command_v = safe_command_v
        self.t0_ns = 0
        self.cycles = 0
        self.command_v = safe_command_v
        self.missing_frames = 0
        self.timing_us = 0  # published on the status frame; set by the housekeeping thread
        self.loop_fault = Fault.NONE  # set by the loop (pacer) before a cycle
        self.tracking_error_m = 0.0
        self.status_error_max_m = 0.0  # largest |e| since the last status frame (sent on it)
        self.last_stepped_ns = 0
        self.stepped = False  # the controller ran in the last cycle (run records)
        self.gaps = 0  # controller steps that followed missed samples
        self.late_frames = 0  # sensor frames that arrived after their cycle's deadline
        self.seen_seq = (0, 0)
        self.backlog_cycles = 0  # cycles whose new samples came in a backlog, not stepped on
        self.rearms = 0  # resets that re-armed the checkers
        self.foreign_count = 0    # echoes of one ID in the last window (FOREIGN_SENDER at the limit)
        self.bus_error_count = 0  # bus error frames in the last window (BUS_ERROR at the limit)
        # Rates over the supervisor's windows, from the link's and the checkers' counters.
        self.bus_error_window = WindowCount(supervisor.bus_error_window_cycles)
        # One window per received ID: a sender restart echoes up to max_delta
        # counters on each of its IDs, a second sender keeps echoing on one.
        self.foreign_pos = WindowCount(supervisor.foreign_window_cycles)
        self.foreign_prs = WindowCount(supervisor.foreign_window_cycles)
        self.bus_error_window.reset(link.bus_errors)
        self.foreign_pos.reset(self.sensors.pos_check.echoes)
        self.foreign_prs.reset(self.sensors.prs_check.echoes)

    def start(self, t0_ns: int) -> None:
        """Time origin of the controller's clock (the first cycle's instant)."""
        self.t0_ns = t0_ns

    def bus_fault(self) -> Fault:
        """Faults of the link and of the bus's senders, once a cycle. Real-time safe."""
        link, cfg = self.link, self.supervisor.cfg
        # Every window advances every cycle, whatever else is found; a quiet one
        # (no event in it, none new) is left as it is (WindowCount: the same).
        w = self.bus_error_window
        total = link.bus_errors
        bus_errors = 0 if total == w.total and not w.events else w.update(total)
        s = self.sensors
        w = self.foreign_pos
        total = s.pos_check.echoes
        foreign = 0 if total == w.total and not w.events else w.update(total)
        w = self.foreign_prs
        total = s.prs_check.echoes
        if total != w.total or w.events:
            n = w.update(total)
            if n > foreign:
                foreign = n
        self.foreign_count = foreign
        self.bus_error_count = bus_errors
        if link.bus_off:
            return _BUS_OFF
        if link.error_passive or bus_errors >= cfg.bus_error_frames:
            return _BUS_ERROR
        if self.tx.fail_streak >= cfg.tx_failure_streak:
            return _TX_FAILURE_STREAK
        if foreign >= cfg.foreign_sender_frames:
            return _FOREIGN_SENDER
        return _NONE

    def rearm_inputs(self) -> None:
        """A reset re-arms the E2E checkers (first frame OK_SYNC) and the rate windows."""
        self.sensors.reset()
        self.bus_error_window.reset(self.link.bus_errors)
        self.foreign_pos.reset(self.sensors.pos_check.echoes)
        self.foreign_prs.reset(self.sensors.prs_check.echoes)
        self.rearms += 1

    def cycle(self, k: int, t_ns: int) -> float:
        """Run cycle ``k`` scheduled at ``t_ns``; returns the command sent (V). Real-time safe."""
        sensors = self.sensors
        link = self.link
        offer = sensors.offer
        sup = self.supervisor
        if sup.reset_requested and sup.state == _FAULT:  # sup.reset_pending, inlined
            self.rearm_inputs()
        sync_master = self._sync_master
        if sync_master:
            # Frames that missed the previous cycle's deadline belong to an older
            # sample: take them now, so they cannot pass for this cycle's.
            self.late_frames += link.drain(offer, 16)
            self._send_sync((k & 0xFF,))
            pos0, prs0 = sensors.position_seq, sensors.pressure_seq
            # A late wake sends SYNC late: the sensors answer SYNC, not the schedule.
            now = link.clock_ns()
            deadline = (now if now > t_ns else t_ns) + self.gather_ns  # min(.., cap) without the builtin
            cap = t_ns + self.gather_cap_ns
            if cap < deadline:
                deadline = cap
        else:
            # Free-running sensors: whatever arrived since the last cycle is new.
            pos0, prs0 = self.seen_seq
            deadline = t_ns + self.gather_ns
        waiter_recv = self.waiter.recv
        while sensors.position_seq == pos0 or sensors.pressure_seq == prs0:
            frame = waiter_recv(link, deadline)
            if frame is None:
                self.missing_frames += 1
                break
            offer(*frame)
        else:
            # Both arrived: take whatever else is already queued, so the newest
            # sample is used and a backlog shows itself in this cycle.
            link.drain(offer, 16)
        if not sync_master:
            self.late_frames += link.drain(offer, 16)  # keep only the newest
        pos1, prs1 = sensors.position_seq, sensors.pressure_seq
        self.seen_seq = (pos1, prs1)
        new_data = pos1 != pos0 and prs1 != prs0
        # New samples from a backlog (after a stall, in a burst) are not live:
        # not stepped on; the controller sees a gap when live data returns.
        fresh_data = new_data and sensors.live(link.clock_ns())
        if new_data and not fresh_data:
            self.backlog_cycles += 1
        run = sup.evaluate(sensors, fresh_data, self.loop_fault, self.bus_fault())
        u = self.safe_command_v
        self.stepped = False
        if run:
            t = (t_ns - self.t0_ns) * 1e-9
            ctrl = self.control
            if sup.just_armed:
                ctrl.reset(t, sensors.position_m)
                self.last_stepped_ns = t_ns - self.period_ns
            if fresh_data:
                gap = (t_ns - self.last_stepped_ns) // self.period_ns - 1
                if gap > 0:
                    self.gaps += 1
                    ctrl.notice_gap(gap)
                y = sensors.position_m
                u = ctrl.step(t, y, sensors.velocity_m_s, sensors.p1_pa, sensors.p2_pa)
                self.last_stepped_ns = t_ns
                self.stepped = True
                e = self.tracking_error_m = y - ctrl.controller.reference_position
                if e < 0.0:
                    e = -e
                if e > self.status_error_max_m:
                    self.status_error_max_m = e
            else:
                # No new sample this cycle: hold the last command (the supervisor
                # times the sensors out if this goes on) and treat it as a gap.
                u = self.command_v
            if not sup.check_output(u, self.tracking_error_m):
                u = self.safe_command_v
        self.command_v = u
        self._send_valve((u, 1.0 if sup.state == _ARMED else 0.0))  # sup.armed, inlined
        self.cycles = cycles = self.cycles + 1
        if cycles % self.status_every == 0:
            self.send_status()
        return u

    def send_status(self) -> None:
        sup = self.supervisor
        # The codec saturates the jitter and the error at their DBC ranges; a NaN error
        # (a diverged controller) goes out as the codec's safe value.
        self.tx.send("controller_status", (int(sup.state), int(sup.fault), self.cycles & 0xFFFF,
                                           self.timing_us, self.status_error_max_m))
        self.status_error_max_m = 0.0

    def send_safe(self) -> None:
        """The safe command, outside the cycle (stop, fault exit). Real-time safe."""
        self.command_v = self.safe_command_v
        self.tx.send("valve", (self.safe_command_v, 0.0))


__all__ = ["ControllerNode", "ControllerNodeConfig", "PeerWaiter", "RealTimeWaiter", "State", "Fault"]

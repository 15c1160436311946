"""The plant emulator as a CAN node: valve commands in, sensor frames out.

In ``sync`` mode it samples and publishes on every SYNC frame and then
advances the model to the next SYNC by as many periods as the SYNC counter
says passed (exactly one in lockstep; more after missed cycles, so that a
stalled controller costs the emulated axis what it costs a real one, with
the valve holding its last command meanwhile).  The counter, not the receipt
time, measures the gap: receipt jitter must not warp emulated time.  In ``free`` mode it runs at its own
period from its own clock.  The newest valid valve command is held (ZOH);
like a real servo valve it falls back to its safe command (spool centred)
when valid, enabled commands stop for ``command_timeout_s`` or
``e2e.max_consecutive_errors`` command frames in a row are rejected, and
follows commands again when they return.  The command-loss timer runs on the
emulator's own clock in every mode (:meth:`EmulatorNode.service`): in sync
mode a dead controller sends no SYNC either, and the valve must centre all
the same.  ``EMULATOR_STATUS`` reports which, at once on a change to
fail-safe.

SYNC is trusted no more than any frame: it carries E2E (CRC, alive counter,
DLC) and its period counter may advance by at most ``max_sync_jump`` at a
time, or by as many periods as the emulator's own clock saw pass since the
previous SYNC (a real controller stall: the plant moves on through it).  A
SYNC whose alive counter jumps by more than ``e2e.max_delta``, or whose
period counter jumps further than both allow, is an emulator FAULT, not
elapsed time: the frame is dropped (no sample, no leap of emulated time),
``sync_faults`` counts it, the next SYNC is taken as the new reference
without catching up, and the valve is held at its safe command until
``max(1, e2e.resync_frames)`` good SYNCs have followed.  Corrupt and repeated SYNCs are only counted.  SYNCs that arrive in
a burst (a queue of them after the emulator stalled) still advance the model
one period each, but only the live ones are answered with sensor frames: a
real sensor does not publish the past.

Pure node logic over an injected link and clock: :meth:`EmulatorNode.on_frame`
and :meth:`EmulatorNode.service` are all a loop calls; :func:`run_realtime`
is that loop for a process of its own.
"""
from __future__ import annotations

import math
import time

from drivers import DriverConfigError
from drivers.e2e import COUNTER_JUMP, OK_SYNC, E2EChecker
from plant_emulator.config import EmulatorConfig
from plant_emulator.side import PlantSide
from runtime.control.supervisor import WindowCount
from runtime.frames import CommandInput, Transmitter

RUNNING, VALVE_FAILSAFE, FAULT = 0, 1, 2
_isfinite = math.isfinite
SYNC_PERIOD_MODULO = 256  # SYNC_Counter is 8 bits


class EmulatorNode:
    """One emulated axis on one link."""

    def __init__(self, plant_side, link, layout, cfg: EmulatorConfig, period_s: float,
                 clock_ns=time.monotonic_ns, e2e=None, extra_command_delay_cycles: int = 0):
        self.plant = plant_side
        self.link = link
        self.cfg = cfg
        self.clock_ns = clock_ns
        self.period_s = period_s
        self.sample_period_ns = int(round((cfg.free_period_s or period_s) * 1e9))
        self.commands = CommandInput(layout, e2e, period_s)
        self.max_consecutive_errors = self.commands.check.max_consecutive_errors
        self.sync_id = layout["sync"].can_id
        # The alive counter counts SYNCs sent (its jumps are lost frames); the
        # period counter counts periods (a stalled controller skips some).
        self.sync_check = E2EChecker.for_codec(layout["sync"], e2e, self.sample_period_ns * 1e-9)
        resync = e2e.resync_frames if e2e is not None else 3
        self.sync_fault_hold = max(1, resync)
        self.rx_ids = frozenset((self.sync_id,)) | self.commands.rx_ids
        self.tx = Transmitter(link, layout, ("position", "pressure", "emulator_status"))
        self._send_position = self.tx.sender("position")  # sample()'s two frames, looked up once
        self._send_pressure = self.tx.sender("pressure")
        self.timeout_ns = int(cfg.command_timeout_s * 1e9)
        self.status_every = max(1, int(round(cfg.status_period_s / period_s)))
        # Commands held back to emulate a transport longer than one cycle.
        self.pipeline = [cfg.safe_command_v] * extra_command_delay_cycles
        self.state = VALVE_FAILSAFE
        self.samples = 0
        self.next_sample_ns = None
        self.applied_v = cfg.safe_command_v
        self.failsafe_events = 0
        self.sample_state = (0.0, 0.0, 0.0, 0.0)  # true (y, ẏ, P1, P2) at the last sample
        # Injected faults (tests, fault drills); mutable while running.
        self.stop_sensors_after = cfg.stop_sensors_after_samples
        self.corrupt_every = cfg.corrupt_every
        self.position_offset_m = 0.0
        self.pressure_offset_pa = 0.0
        self.last_sync_counter = None
        self.last_sync_rx_ns = None
        self.sync_codec = layout["sync"]
        if self.sync_codec.e2e is None:
            raise DriverConfigError("layout", "the SYNC frame needs E2E (counter, crc, data_id in the frame mapping)")
        self.max_sync_jump = cfg.max_sync_jump
        self.catch_up_periods = 0  # periods the plant advanced beyond one per SYNC (missed cycles)
        self.sync_faults = 0       # SYNCs dropped for a counter jump (the valve held safe)
        self.sync_rejected = 0     # SYNCs failing E2E (corrupt, repeated, jumped)
        self.syncs_unanswered = 0  # burst SYNCs integrated without publishing
        self.nonfinite_samples = 0  # samples of a non-finite plant state, not published
        self.fault_syncs_left = 0  # good SYNCs still needed before the valve follows commands again
        window = max(1, int(round(cfg.foreign_sender_window_s / (self.sample_period_ns * 1e-9))))
        self.foreign_window = WindowCount(window)
        self.foreign_frames = cfg.foreign_sender_frames
        self.foreign_hold = window
        self.foreign_hold_left = 0   # samples the valve stays safe after a second valve sender was seen
        self.foreign_sender_events = 0
        # Settings read on every frame or sample, looked up once (cfg is frozen).
        self._sync_mode = cfg.mode == "sync"
        self._free_mode = cfg.mode == "free"
        self._safe_v = cfg.safe_command_v
        self._hold_periods = self.timeout_ns // self.sample_period_ns

    def _command_lost(self, now_ns: int) -> bool:
        c = self.commands
        return (c.rx_ns < 0 or not c.enabled or now_ns - c.rx_ns > self.timeout_ns
                or c.check.consecutive_errors >= self.max_consecutive_errors)

    def applied_command(self, now_ns: int) -> float:
        """The command the valve follows now: newest valid one, or safe after a timeout or a fault."""
        c = self.commands
        w = self.foreign_window
        echoes = c.check.echoes
        # A quiet window (no echo in it, none new) is left as it is: WindowCount.quiet.
        if (echoes != w.total or w.events) and w.update(echoes) >= self.foreign_frames:
            if not self.foreign_hold_left:
                self.foreign_sender_events += 1
            self.foreign_hold_left = self.foreign_hold
        if self.foreign_hold_left:
            self.foreign_hold_left -= 1
            self.state = FAULT
            return self._safe_v
        if self.fault_syncs_left:
            self.state = FAULT
            return self._safe_v
        # _command_lost(now_ns), inlined.
        if (c.rx_ns < 0 or not c.enabled or now_ns - c.rx_ns > self.timeout_ns
                or c.check.consecutive_errors >= self.max_consecutive_errors):
            if self.state != VALVE_FAILSAFE:
                self.failsafe_events += 1
            self.state = VALVE_FAILSAFE
            return self._safe_v
        self.state = RUNNING
        return c.command_v

    def _fail_safe_now(self, state: int, now_ns: int) -> None:
        """Centre the valve at once (outside a sample) and say so on the bus (once per change:
        a flood of forged frames must not become a flood of status frames)."""
        changed = state != self.state
        if state == VALVE_FAILSAFE and changed:
            self.failsafe_events += 1
        self.state = state
        safe = self.cfg.safe_command_v
        self.applied_v = safe
        for i in range(len(self.pipeline)):
            self.pipeline[i] = safe
        if changed:
            self.send_status(now_ns)

    def _stall_explains(self, delta: int, t_rx_ns: int) -> bool:
        """A period-counter jump beyond ``max_sync_jump`` that the emulator's own clock confirms:
        the controller really missed that many cycles (a host stall), so the plant keeps moving
        through them as a real one would.  Half a period of receipt jitter either way is allowed;
        a jump near the counter's wrap cannot be told from a wrap and is refused."""
        if delta < 1 or self.last_sync_rx_ns is None:
            return False
        elapsed = (t_rx_ns - self.last_sync_rx_ns) / self.sample_period_ns
        return delta <= elapsed + 1.5 and elapsed < SYNC_PERIOD_MODULO - 2

    def _sync_fault(self, now_ns: int) -> None:
        """Drop this SYNC, hold the valve safe, re-lock on whatever SYNC comes next (without a leap)."""
        self.sync_faults += 1
        self.fault_syncs_left = self.sync_fault_hold
        self.sync_check.reset()
        self.last_sync_counter = None
        self.last_sync_rx_ns = None
        self._fail_safe_now(FAULT, now_ns)

    def on_frame(self, can_id: int, data: bytes, t_rx_ns: int) -> None:
        """Handle one received frame. Real-time safe."""
        if can_id == self.sync_id:
            if self._sync_mode:
                self.on_sync(data, t_rx_ns)
        else:
            self.commands.offer(can_id, data, t_rx_ns)

    def on_sync(self, data: bytes, t_rx_ns: int) -> None:
        """One SYNC (sync mode): check it, catch up missed periods, sample. Real-time safe."""
        chk = self.sync_check
        bursts = chk.bursts
        status = chk.check(data, t_rx_ns)
        if status > OK_SYNC:
            self.sync_rejected += 1
            if status == COUNTER_JUMP:
                self._sync_fault(t_rx_ns)
            return
        counter = int(self.sync_codec.decode(data)[0])
        last = self.last_sync_counter
        gap = 0
        if last is not None and status != OK_SYNC:
            delta = (counter - last) % SYNC_PERIOD_MODULO
            if not 1 <= delta <= self.max_sync_jump and not self._stall_explains(delta, t_rx_ns):
                # A valid frame whose period counter leaps (or stands still)
                # without the time having passed: forged or broken; never
                # emulated time.
                self._sync_fault(t_rx_ns)
                return
            gap = delta - 1
        self.last_sync_counter = counter
        self.last_sync_rx_ns = t_rx_ns
        if self.fault_syncs_left:
            self.fault_syncs_left -= 1
        # Periods since the previous SYNC; the first of them was integrated
        # right after that SYNC's sample.  The valve holds its command until
        # the command timeout, then centres, exactly as it would in real time.
        if gap:
            hold = self._hold_periods
            for i in range(gap):
                if i == hold and self.state == RUNNING:
                    self.state = VALVE_FAILSAFE
                    self.failsafe_events += 1
                self.plant.advance(self.applied_v if i < hold else self._safe_v)
                self.catch_up_periods += 1
        publish = chk.bursts == bursts  # a SYNC in a burst is answered by the newest only
        if not publish:
            self.syncs_unanswered += 1
        self.sample(t_rx_ns, publish)

    def sample(self, now_ns: int, publish: bool = True) -> None:
        """Publish this sample's sensors, then advance the model one period."""
        u = self.applied_command(now_ns)
        if self.pipeline:
            self.pipeline.append(u)
            u = self.pipeline.pop(0)
        self.applied_v = u
        plant = self.plant
        a = plant.axis
        self.sample_state = (a.y, a.v, a.p1, a.p2)
        y, v, p1, p2 = plant.sample()
        n = self.samples
        if not (_isfinite(y) and _isfinite(v) and _isfinite(p1) and _isfinite(p2)):
            # A plant integrated past any use has nothing to measure; the codec
            # would send NaN as a plausible 0 and ±inf as a range end.  Its
            # sensors fall silent instead, as a dead sensor's do: the
            # controller's SENSOR_TIMEOUT latches and makes the valve safe.
            self.nonfinite_samples += 1
            publish = False
        if publish and (self.stop_sensors_after < 0 or n < self.stop_sensors_after):
            y += self.position_offset_m
            dp = self.pressure_offset_pa
            every = self.corrupt_every
            if every and n % every == every - 1:
                self._send_corrupted("position", (y, v))
            else:
                self._send_position((y, v))
            self._send_pressure((p1 + dp, p2 + dp))
        plant.advance(u)
        self.samples = n + 1
        if self.samples % self.status_every == 0:
            self.send_status(now_ns)

    def send_status(self, now_ns: int) -> None:
        c = self.commands
        age_ms = (now_ns - c.rx_ns) / 1e6 if c.rx_ns >= 0 else 65535
        self.tx.send("emulator_status", (self.state, min(age_ms, 65535), self.samples & 0xFFFF))

    def _send_corrupted(self, name: str, values) -> None:
        codec = self.tx.codecs[name]
        c = self.tx.counters[name]
        self.tx.counters[name] = c + 1
        data = bytearray(codec.encode(values, c))
        data[0] ^= 0x5A  # the CRC byte
        self.link.send(codec.can_id, bytes(data))

    def poll(self) -> int:
        """Handle every frame already waiting; never waits."""
        return self.link.drain(self.on_frame, 64)

    def service(self, now_ns: int) -> None:
        """Timers: the command-loss timer (every mode) and the free-running sample clock. Real-time safe."""
        if not self._free_mode:
            # No SYNC drives a sample when the controller is dead: the valve's
            # own timer must centre it.  (_command_lost, inlined: twice a cycle in lockstep.)
            if self.state == RUNNING:
                c = self.commands
                if (c.rx_ns < 0 or not c.enabled or now_ns - c.rx_ns > self.timeout_ns
                        or c.check.consecutive_errors >= self.max_consecutive_errors):
                    self._fail_safe_now(VALVE_FAILSAFE, now_ns)
            return
        if self.next_sample_ns is None:
            self.next_sample_ns = now_ns
        if now_ns >= self.next_sample_ns:
            self.sample(now_ns)
            self.next_sample_ns += self.sample_period_ns
            if now_ns >= self.next_sample_ns:  # fell behind: skip ahead, never burst
                missed = (now_ns - self.next_sample_ns) // self.sample_period_ns + 1
                self.next_sample_ns += missed * self.sample_period_ns

    def next_wake_ns(self, now_ns: int) -> int:
        """When :meth:`service` must run next: the sample clock, or the command deadline."""
        if self._free_mode and self.next_sample_ns is not None:
            return self.next_sample_ns
        wake = now_ns + self.sample_period_ns
        c = self.commands
        if self.state == RUNNING and c.rx_ns >= 0:
            wake = min(wake, c.rx_ns + self.timeout_ns + 1)
        return wake


def run_realtime(node: EmulatorNode, should_stop, clock_ns=time.monotonic_ns) -> None:
    """The emulator's own loop: wait for frames until its next timer, handle, repeat."""
    recv = node.link.recv
    while not should_stop():
        now = clock_ns()
        node.service(now)
        wait_ns = node.next_wake_ns(now) - clock_ns()
        frame = recv(max(0.0, min(wait_ns * 1e-9, 0.05)))
        if frame is not None:
            node.on_frame(*frame)
            node.poll()


def build_emulator(cfg, case: int, link, layout, *, clock_ns=time.monotonic_ns, emulator_cfg=None) -> EmulatorNode:
    """The plant emulator node of configuration ``cfg``; a loop delay above one cycle is emulated inside it."""
    return EmulatorNode(PlantSide(cfg, case), link, layout, emulator_cfg or cfg.emulator, cfg.loop.period_s,
                        clock_ns=clock_ns, e2e=cfg.e2e,
                        extra_command_delay_cycles=max(0, cfg.loop.command_delay_cycles - 1))

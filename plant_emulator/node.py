"""The plant emulator as a CAN node: valve commands in, sensor frames out.

In ``sync`` mode it samples and publishes on every SYNC frame and then
advances the model to the next SYNC by as many periods as the SYNC counter
says passed (exactly one in lockstep; more after missed cycles, so that a
stalled controller costs the emulated axis what it costs a real one, with
the valve holding its last command meanwhile).  The counter, not the receipt
time, measures the gap: receipt jitter must not warp emulated time.  In ``free`` mode it runs at its own
period from its own clock.  The newest valid valve command is held (ZOH);
like a real servo valve it falls back to its safe command (spool centred)
when valid, enabled commands stop for ``command_timeout_s``, and follows
commands again when they return.  ``EMULATOR_STATUS`` reports which.

Pure node logic over an injected link and clock: :meth:`EmulatorNode.on_frame`
and :meth:`EmulatorNode.service` are all a loop calls; :func:`run_realtime`
is that loop for a process of its own.
"""
from __future__ import annotations

import time

from plant_emulator.config import EmulatorConfig

from plant_emulator.side import PlantSide
from runtime.frames import CommandInput, Transmitter

RUNNING, VALVE_FAILSAFE, FAULT = 0, 1, 2
# At most this many missed periods are integrated on one SYNC (an 8-bit counter wraps at 256).
MAX_CATCH_UP_PERIODS = 255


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
        self.commands = CommandInput(layout, e2e)
        self.sync_id = layout["sync"].can_id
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
        self.sync_codec = layout["sync"]
        self.sync_modulo = 256
        self.catch_up_periods = 0  # periods the plant advanced beyond one per SYNC (missed cycles)

    def applied_command(self, now_ns: int) -> float:
        """The command the valve follows now: newest valid one, or safe after a timeout."""
        c = self.commands
        if c.rx_ns < 0 or not c.enabled or now_ns - c.rx_ns > self.timeout_ns:
            if self.state != VALVE_FAILSAFE:
                self.failsafe_events += 1
            self.state = VALVE_FAILSAFE
            return self.cfg.safe_command_v
        self.state = RUNNING
        return c.command_v

    def on_frame(self, can_id: int, data: bytes, t_rx_ns: int) -> None:
        """Handle one received frame. Real-time safe."""
        if can_id == self.sync_id:
            if self.cfg.mode == "sync":
                counter = int(self.sync_codec.decode(data)[0])
                last, self.last_sync_counter = self.last_sync_counter, counter
                if last is not None:
                    # Periods since the previous SYNC; the first of them was
                    # integrated right after that SYNC's sample.
                    # The valve holds its command until the command timeout,
                    # then centres, exactly as it would in real time.
                    gap = min((counter - last) % self.sync_modulo - 1, MAX_CATCH_UP_PERIODS)
                    hold = self.timeout_ns // self.sample_period_ns
                    for i in range(gap):
                        if i == hold and self.state != VALVE_FAILSAFE:
                            self.state = VALVE_FAILSAFE
                            self.failsafe_events += 1
                        self.plant.advance(self.applied_v if i < hold else self.cfg.safe_command_v)
                        self.catch_up_periods += 1
                self.sample(t_rx_ns)
        else:
            self.commands.offer(can_id, data, t_rx_ns)

    def sample(self, now_ns: int) -> None:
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
        if self.stop_sensors_after < 0 or n < self.stop_sensors_after:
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
        """Timers: the free-running sample clock. Real-time safe."""
        if self.cfg.mode != "free":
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
        if self.cfg.mode == "free" and self.next_sample_ns is not None:
            return self.next_sample_ns
        return now_ns + self.sample_period_ns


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

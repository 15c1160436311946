"""Safety supervisor, LinuxCNC-style: start safe, arm on request, latch every fault.

Pure logic with no I/O, no clock and no logging: each cycle the controller node
hands it what it observed (:meth:`Supervisor.evaluate`) and gets back whether
the controller may drive the valve.  The node sends the safe command in the
same cycle whenever :attr:`Supervisor.armed` is False.

States (also on the CONTROLLER_STATUS frame, ``CST_State``)::

    WAIT_SENSORS ──N valid cycles──▶ READY ──enable──▶ ARMED
         ▲                                              │ any fault
         └──────────── reset (explicit) ◀──── FAULT ◀───┘

- Never armed at start.  Arming needs ``arm_after_valid_cycles`` consecutive
  cycles of valid, fresh sensor data, then an enable request, and the axis
  at rest: ``|velocity| ≤ arm_velocity_max_m_s`` in the arming cycle.  The
  reference starts at rest from the measured position; an axis still
  moving (after a fault, under a load) would see a step in tracking error.
- On arming the node restarts the trajectory at the measured position (no
  step) and the controller's adaptive estimates start again from their
  configured initial values: a re-arm after a fault does not inherit
  estimates that may have been learnt from the faulty data.
- A fault latches its code (the first one wins) and is cleared only by an
  explicit reset; after a reset the supervisor waits for valid inputs again
  (WAIT_SENSORS → READY), and re-arms if enable is still requested.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from runtime.errors import fail


class State(enum.IntEnum):
    INIT = 0
    WAIT_SENSORS = 1
    READY = 2
    ARMED = 3
    FAULT = 4
    STOPPING = 5


class Fault(enum.IntEnum):
    """Latched fault codes (``CST_FaultCode``); stable, documented in README."""

    NONE = 0
    SENSOR_TIMEOUT = 1
    E2E_ERROR_STREAK = 2
    POSITION_OUT_OF_RANGE = 3
    PRESSURE_OUT_OF_RANGE = 4
    VELOCITY_OUT_OF_RANGE = 5
    NONFINITE_COMMAND = 6
    TRACKING_ERROR = 7
    OVERRUN_STREAK = 8
    LOOP_STALL = 9
    BUS_ERROR = 10
    BUS_OFF = 11
    TX_FAILURE_STREAK = 12
    FOREIGN_SENDER = 13


@dataclass(frozen=True)
class SupervisorConfig:
    arm_after_valid_cycles: int = field(default=10, metadata={"range": (1, 1_000_000)})
    # Arm as soon as READY (emulated rigs, sim); a rig arms on an explicit enable.
    auto_enable: bool = False
    # Arm only while the measured |velocity| is at most this (the axis at rest):
    # the reference starts at rest, so arming a moving axis is a tracking step.
    arm_velocity_max_m_s: float = field(default=0.005, metadata={"range_open": (0.0, 1e3)})
    # No new sensor sample for this long of the loop's running time: fault.
    sensor_timeout_s: float = field(default=5e-3, metadata={"range_open": (0.0, 10.0)})
    e2e_error_streak: int = field(default=3, metadata={"range": (1, 1000)})
    position_min_m: float = -1.4
    position_max_m: float = 1.4
    velocity_limit_m_s: float = field(default=3.0, metadata={"range_open": (0.0, 1e3)})
    pressure_min_pa: float = -1e5
    pressure_max_pa: float = 9.5e6
    tracking_error_limit_m: float = field(default=0.02, metadata={"range_open": (0.0, 100.0)})
    tx_failure_streak: int = field(default=5, metadata={"range": (1, 1000)})
    # The valve command while not armed or faulted: the spool's null (a small
    # bias at most, never a motion command).
    safe_command_v: float = field(default=0.0, metadata={"range": (-1.0, 1.0)})
    # BUS_ERROR: this many error frames reporting a bus error, protocol
    # violation, missing ACK or TX timeout within bus_error_window_s (the
    # window in loop cycles, at least one); the controller going error-passive
    # is BUS_ERROR at once, bus-off is BUS_OFF.
    bus_error_frames: int = field(default=10, metadata={"range": (1, 100_000)})
    bus_error_window_s: float = field(default=0.1, metadata={"range_open": (0.0, 10.0)})
    # FOREIGN_SENDER: this many CRC-valid frames of one of our own receive IDs
    # carrying a repeated or older counter within foreign_sender_window_s: a
    # second node sends our frames (on a healthy bus a repeat is a rare CAN
    # retransmission; a sender's restart echoes at most e2e.max_delta, which
    # this must exceed).
    foreign_sender_frames: int = field(default=5, metadata={"range": (1, 10_000)})
    foreign_sender_window_s: float = field(default=0.1, metadata={"range_open": (0.0, 10.0)})

    def __post_init__(self) -> None:
        if not self.position_min_m < self.position_max_m:
            fail("position_min_m", f"{self.position_min_m} must be below position_max_m = {self.position_max_m}")
        if not self.pressure_min_pa < self.pressure_max_pa:
            fail("pressure_min_pa", f"{self.pressure_min_pa} must be below pressure_max_pa = {self.pressure_max_pa}")


class WindowCount:
    """Events in the last ``cycles`` loop cycles, from a monotonic event counter.

    ``update(total)`` once a cycle with the counter's current value returns how
    many events the last ``cycles`` cycles brought (this one included).  A ring
    of per-cycle increments allocated once: real-time safe, ints only.

    ``total`` (the counter's value at the last update) and ``events`` (the
    count in the window) are plain attributes.  While ``events`` is 0 every
    increment in the ring is 0 (the counter only grows), and a ring of zeros
    is the same whatever slot comes next: so a cycle whose counter still
    equals ``total`` with ``events`` 0 may skip ``update`` -- the window is
    unchanged and counts 0 -- which is what the nodes do on their hot path
    (:meth:`quiet`, inlined there).
    """

    __slots__ = ("cycles", "_ring", "_i", "events", "total")

    def __init__(self, cycles: int):
        self.cycles = max(1, int(cycles))
        self._ring = [0] * self.cycles
        self.reset(0)

    def reset(self, total: int = 0) -> None:
        ring = self._ring
        for i in range(len(ring)):
            ring[i] = 0
        self._i = 0
        self.events = 0
        self.total = total

    def quiet(self, total: int) -> bool:
        """No event in the window and none new: ``update(total)`` would change nothing and return 0."""
        return total == self.total and not self.events

    def update(self, total: int) -> int:
        d = total - self.total
        self.total = total
        i = self._i
        self.events += d - self._ring[i]
        self._ring[i] = d
        self._i = i + 1 if i + 1 < self.cycles else 0
        return self.events


# Module-level aliases for the per-cycle paths: ``State.ARMED`` is an enum class
# attribute look-up (~65 ns), a global is a dict read.
_WAIT_SENSORS, _READY, _ARMED, _FAULT, _STOPPING = (State.WAIT_SENSORS, State.READY, State.ARMED, State.FAULT,
                                                    State.STOPPING)
_NONE = Fault.NONE
_isfinite = math.isfinite


class Supervisor:
    """Per-cycle arming and fault latching; see the module docstring."""

    def __init__(self, cfg: SupervisorConfig, period_s: float):
        self.cfg = cfg
        self.bus_error_window_cycles = max(1, int(round(cfg.bus_error_window_s / period_s)))
        self.foreign_window_cycles = max(1, int(round(cfg.foreign_sender_window_s / period_s)))
        # Sensor timeout in the loop's own cycles: while the whole machine
        # stalls no cycle runs, and a stall is the pacer's to count, not a
        # sensor fault.  Wall-clock age still guards the values a cycle uses.
        self.timeout_cycles = max(1, int(round(cfg.sensor_timeout_s / period_s)))
        self.stale_cycles = 0
        self.state = State.WAIT_SENSORS
        self.fault = Fault.NONE
        self.valid_cycles = 0
        self.enable_requested = cfg.auto_enable
        self.reset_requested = False
        self.just_armed = False
        self.faults_latched = 0
        self._limits_of = None  # inputs_fault's limits were unpacked from this cfg
        self._limits = ()

    @property
    def armed(self) -> bool:
        return self.state == _ARMED

    def request_enable(self, on: bool = True) -> None:
        self.enable_requested = on

    def request_reset(self) -> None:
        self.reset_requested = True

    @property
    def reset_pending(self) -> bool:
        """A reset that the next :meth:`evaluate` will carry out (the node re-arms its checkers)."""
        return self.reset_requested and self.state == _FAULT

    def latch(self, fault: Fault) -> None:
        """Enter FAULT with ``fault`` unless one is already latched. Real-time safe."""
        if self.state != State.FAULT:
            self.state = State.FAULT
            self.fault = fault
            self.faults_latched += 1

    def inputs_fault(self, sensors, fresh_data: bool) -> Fault:
        """The first input problem visible this cycle, or NONE. Real-time safe."""
        cfg = self.cfg
        if cfg is not self._limits_of:  # the limits, unpacked once per configuration
            self._limits = (cfg.e2e_error_streak, cfg.position_min_m, cfg.position_max_m, -cfg.velocity_limit_m_s,
                            cfg.velocity_limit_m_s, cfg.pressure_min_pa, cfg.pressure_max_pa)
            self._limits_of = cfg
        streak, y_lo, y_hi, v_lo, v_hi, lo, hi = self._limits
        if sensors.error_streak() >= streak:
            return Fault.E2E_ERROR_STREAK
        self.stale_cycles = stale = 0 if fresh_data else self.stale_cycles + 1
        if stale >= self.timeout_cycles or sensors.position_rx_ns < 0 or sensors.pressure_rx_ns < 0:
            return Fault.SENSOR_TIMEOUT
        if not (y_lo <= sensors.position_m <= y_hi):
            return Fault.POSITION_OUT_OF_RANGE
        if not (v_lo <= sensors.velocity_m_s <= v_hi):  # |v| <= limit (NaN fails), without abs()
            return Fault.VELOCITY_OUT_OF_RANGE
        if not (lo <= sensors.p1_pa <= hi and lo <= sensors.p2_pa <= hi):
            return Fault.PRESSURE_OUT_OF_RANGE
        return _NONE

    def evaluate(self, sensors, fresh_data: bool, loop_fault: Fault = Fault.NONE,
                 bus_fault: Fault = Fault.NONE) -> bool:
        """Advance the state machine before the controller runs; True if it may run.

        ``fresh_data``: both sensor frames of this cycle arrived;
        ``loop_fault``: the pacer's latched fault mapped to a :class:`Fault`;
        ``bus_fault``: bus-off, error or transmit-failure streak.  Real-time safe.
        """
        self.just_armed = False
        fault = loop_fault or bus_fault or self.inputs_fault(sensors, fresh_data)
        st = self.state
        if st == _ARMED:  # the steady state, tested first (the order below does not matter for it)
            self.reset_requested = False
            if fault:
                self.latch(fault)
                return False
            return True
        if st == _FAULT:
            if self.reset_requested:
                self.reset_requested = False
                self.fault = _NONE
                self.state = st = _WAIT_SENSORS
                self.valid_cycles = 0
            else:
                return False
        self.reset_requested = False
        if st == _STOPPING:
            return False
        # WAIT_SENSORS / READY: loop and bus faults latch even unarmed; input
        # problems are simply "not ready yet".
        if loop_fault or bus_fault:
            self.latch(loop_fault or bus_fault)
            return False
        if fault or not fresh_data:
            self.valid_cycles = 0
            self.state = _WAIT_SENSORS
            return False
        self.valid_cycles += 1
        if self.valid_cycles >= self.cfg.arm_after_valid_cycles:
            self.state = _READY
            if self.enable_requested and abs(sensors.velocity_m_s) <= self.cfg.arm_velocity_max_m_s:
                self.state = _ARMED
                self.just_armed = True
                return True
        return False

    def check_output(self, command_v: float, tracking_error_m: float) -> bool:
        """After the controller ran: False (and FAULT) if its output cannot be trusted."""
        if not _isfinite(command_v):
            self.latch(Fault.NONFINITE_COMMAND)
            return False
        if not abs(tracking_error_m) <= self.cfg.tracking_error_limit_m:
            self.latch(Fault.TRACKING_ERROR)
            return False
        return True

    def stop(self) -> None:
        self.state = State.STOPPING

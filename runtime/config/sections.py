"""The runtime's own configuration sections: the loop's timing and the controller node.

Plain frozen dataclasses on the config floor, so that the tree can hold them
without importing the real-time machinery or the node that use them.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from runtime.errors import fail

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class LoopConfig:
    """Timing of the fixed-rate loop and the real-time set-up of its thread.

    ``gil_switch_interval_s`` and ``housekeeping_interval_s`` are additions to
    the minimal set: the first bounds how long the loop thread can wait for
    the GIL held by another Python thread (CPython's default is 5 ms, i.e.
    five whole periods at 1 kHz); the second is the stats/watchdog tick.
    """

    period_s: float = field(default=1e-3, metadata={"range": (1e-5, 1.0)})
    # Whole periods between the sample a command is computed from and the
    # moment it reaches the valve: 1 on a CAN rig (the command of cycle k acts
    # from k+1); 0 only in the paper's idealised direct simulation.
    command_delay_cycles: int = field(default=1, metadata={"range": (0, 100)})
    spin_margin_s: float = field(default=2e-4, metadata={"range": (0.0, 0.01)})
    overrun_fault_streak: int = field(default=5, metadata={"range": (1, 100_000)})
    stall_fault_s: float = field(default=0.5, metadata={"range": (1e-3, 60.0)})
    warn_interval_s: float = field(default=1.0, metadata={"range": (0.0, 3600.0)})
    rt_priority: int = field(default=80, metadata={"range": (0, 99)})
    cpu_affinity: tuple[int, ...] = field(default=(), metadata={"range": (0, 4095)})
    lock_memory: bool = True
    freeze_gc: bool = True
    gil_switch_interval_s: float = field(default=2e-4, metadata={"range": (1e-5, 0.1)})
    housekeeping_interval_s: float = field(default=1.0, metadata={"range": (0.01, 60.0)})

    def __post_init__(self) -> None:
        if self.spin_margin_s >= self.period_s:
            fail("spin_margin_s", f"{self.spin_margin_s!r} must be smaller than period_s={self.period_s!r}")
        if self.stall_fault_s < 2 * self.period_s:
            fail("stall_fault_s", f"{self.stall_fault_s!r} must be at least two periods ({2 * self.period_s!r})")
        if len(set(self.cpu_affinity)) != len(self.cpu_affinity):
            fail("cpu_affinity", f"{list(self.cpu_affinity)} lists a CPU twice")

    @property
    def period_ns(self) -> int:
        return int(round(self.period_s * NS_PER_S))

    @property
    def spin_margin_ns(self) -> int:
        return int(round(self.spin_margin_s * NS_PER_S))

    @property
    def stall_fault_ns(self) -> int:
        return int(round(self.stall_fault_s * NS_PER_S))


@dataclass(frozen=True)
class ControllerNodeConfig:
    sync_master: bool = True
    # Sensor frames of cycle k are awaited for this fraction of the period
    # after SYNC went out, but never past ``gather_cap_fraction`` of the
    # cycle: compute and send must still fit before the next deadline.
    gather_deadline_fraction: float = field(default=0.6, metadata={"range_open": (0.0, 1.0)})
    gather_cap_fraction: float = field(default=0.7, metadata={"range_open": (0.0, 1.0)})
    status_period_s: float = field(default=0.1, metadata={"range_open": (0.0, 60.0)})

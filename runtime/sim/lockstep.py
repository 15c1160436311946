"""Lockstep: the emulator node and the controller node on python-can's in-process bus.

Simulated time advances one period per SYNC.  Both nodes are the very code
that runs in real time; only the clock (:class:`SimClock`, which also stamps
receipt) and the wait (:class:`runtime.node.controller_node.PeerWaiter`: instead of blocking, let the
other node handle what is queued for it) are injected.

A cycle: the controller node sends SYNC k → (waiting for sensor frames) the
emulator handles SYNC, publishes the sample and advances the plant one period
with the command it holds → the controller gathers, runs, sends the command →
the emulator latches it, to apply from sample k+1.  That is the rig's
one-cycle delay; longer delays are emulated inside the emulator node.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import os
import time

from drivers.bus import open_link
from plant_emulator.node import build_emulator
from runtime.control.supervisor import Supervisor
from runtime.errors import ConfigError
from runtime.frames import controller_rx_ids, emulator_rx_ids, layout_for
from runtime.node.control_side import ControlSide
from runtime.node.controller_node import ControllerNode, PeerWaiter
from runtime.sim.direct import Recorder, RunResult, finish

_channel_ids = itertools.count()


class SimClock:
    """Simulated CLOCK_MONOTONIC for lockstep: set by the driver, read by everything."""

    def __init__(self, t_ns: int = 0):
        self.t_ns = t_ns

    def now_ns(self) -> int:
        return self.t_ns


def sim_supervisor_config(cfg):
    """A simulated run starts armed at t = 0 and only stops on divergence."""
    return dataclasses.replace(cfg.supervisor, auto_enable=True, arm_after_valid_cycles=1,
                               tracking_error_limit_m=cfg.sim.divergence_error_m,
                               position_min_m=-math.inf, position_max_m=math.inf,
                               velocity_limit_m_s=math.inf, pressure_min_pa=-math.inf,
                               pressure_max_pa=math.inf)


class LockstepRig:
    """Both nodes on a fresh virtual channel, with a simulated clock."""

    def __init__(self, cfg, controller_name: str, case: int, supervisor_cfg=None,
                 emulator_cfg=None):
        if cfg.loop.command_delay_cycles < 1:
            raise ConfigError("loop.command_delay_cycles",
                              "the bus gives at least one cycle of delay; use --direct for 0")
        self.cfg = cfg
        self.clock = SimClock()
        self.period_ns = int(round(cfg.loop.period_s * 1e9))
        layout = layout_for(cfg)
        channel = f"arcnn-lockstep-{os.getpid()}-{next(_channel_ids)}"
        bus_cfg = dataclasses.replace(cfg.bus, interface="virtual", channel=channel, kwargs={})
        self.control = ControlSide(cfg, controller_name)
        emu_cfg = emulator_cfg or dataclasses.replace(cfg.emulator, mode="sync")
        self.emu_link = open_link(bus_cfg, rx_ids=emulator_rx_ids(layout), clock_ns=self.clock.now_ns)
        self.emulator = build_emulator(cfg, case, self.emu_link, layout, clock_ns=self.clock.now_ns,
                                       emulator_cfg=emu_cfg)
        self.plant = self.emulator.plant
        self.supervisor = Supervisor(supervisor_cfg or sim_supervisor_config(cfg), cfg.loop.period_s)
        self.ctrl_link = open_link(bus_cfg, rx_ids=controller_rx_ids(layout), clock_ns=self.clock.now_ns)
        self.waiter = PeerWaiter([self.emulator], self.clock.now_ns, block=False)
        self.node = ControllerNode(self.control, self.ctrl_link, layout, cfg.node, cfg.loop.period_s,
                                   self.supervisor, self.waiter, e2e=cfg.e2e,
                                   safe_command_v=cfg.supervisor.safe_command_v)
        self.node.start(0)
        self.k = 0

    def step(self) -> float:
        """One period: returns the command the controller sent."""
        self.clock.t_ns = self.k * self.period_ns
        self.emulator.service(self.clock.t_ns)  # free-running mode: its own sample clock
        u = self.node.cycle(self.k, self.clock.t_ns)
        self.emulator.poll()  # latch the command before the next sample
        self.k += 1
        return u

    def close(self) -> None:
        self.ctrl_link.close()
        self.emu_link.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def simulate_over_bus(cfg, controller_name: str, case: int) -> RunResult:
    """Like :func:`runtime.sim.direct.simulate_direct`, with every sample and command crossing the bus."""
    wall0 = time.perf_counter()
    n = int(round(cfg.sim.duration_s / cfg.loop.period_s))
    with LockstepRig(cfg, controller_name, case) as rig:
        rec = Recorder(n, rig.control.controller)
        ts = cfg.loop.period_s
        limit_u = cfg.sim.divergence_command_v * 1e3
        for k in range(n):
            u = rig.step()
            y, v, p1, p2 = rig.emulator.sample_state
            rec.record(k * ts, y, v, p1, p2, rig.plant, rig.control, u)
            if not math.isfinite(u) or abs(u) > limit_u or rig.supervisor.fault:
                break
    return finish(rec.result(controller_name, case, "bus"), cfg, wall0)

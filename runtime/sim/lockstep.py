"""Lockstep: the emulator node and the controller node on an in-process CAN bus.

The bus is ``bus.in_process_interface``: ``arcnn_inproc`` (drivers/inproc.py,
the project's own python-can interface; default) or python-can's ``virtual``.
Both give the same results bit for bit (tests/test_fingerprint.py); a lockstep
run on ours takes less than half the CPU (benchmarks/bench_lockstep.py --virtual).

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
import functools
import itertools
import math
import os
import time

from drivers.bus import open_link
from drivers.link import FakeLink
from plant_emulator.node import build_emulator
from runtime.control.supervisor import Supervisor
from runtime.errors import ConfigError
from runtime.frames import controller_rx_ids, emulator_rx_ids, layout_for
from runtime.node.control_side import ControlSide
from runtime.node.controller_node import ControllerNode, PeerWaiter
from runtime.node.recorder import CycleRecorder, emulator_truth, record_columns
from runtime.sim.direct import Recorder, RunResult, finish

_channel_ids = itertools.count()


class SimClock:
    """Simulated CLOCK_MONOTONIC for lockstep: set by the driver, read by everything."""

    def __init__(self, t_ns: int = 0):
        self.t_ns = t_ns
        # ``now_ns()`` is read about ten times a cycle: a C-level attribute read
        # (functools.partial of getattr) instead of a Python method call.
        self.now_ns = functools.partial(getattr, self, "t_ns")


def sim_supervisor_config(cfg):
    """A simulated run starts armed at t = 0 and only stops on divergence."""
    return dataclasses.replace(cfg.supervisor, auto_enable=True, arm_after_valid_cycles=1,
                               tracking_error_limit_m=cfg.sim.divergence_error_m,
                               position_min_m=-math.inf, position_max_m=math.inf,
                               velocity_limit_m_s=math.inf, pressure_min_pa=-math.inf,
                               pressure_max_pa=math.inf)


class LockstepRig:
    """Both nodes on a fresh in-process channel, with a simulated clock."""

    def __init__(self, cfg, controller_name: str, case: int, supervisor_cfg=None,
                 emulator_cfg=None, fake_links: bool = False):
        """``fake_links``: join the nodes with :class:`drivers.link.FakeLink` instead of a
        python-can bus (the nodes cannot tell; tests show the same bits)."""
        if cfg.loop.command_delay_cycles < 1:
            raise ConfigError("loop.command_delay_cycles",
                              "the bus gives at least one cycle of delay; use --direct for 0")
        self.cfg = cfg
        self.clock = SimClock()
        self.period_ns = int(round(cfg.loop.period_s * 1e9))
        layout = layout_for(cfg)
        channel = f"arcnn-lockstep-{os.getpid()}-{next(_channel_ids)}"
        bus_cfg = cfg.bus.in_process(channel)
        self.control = ControlSide(cfg, controller_name)
        emu_cfg = emulator_cfg or dataclasses.replace(cfg.emulator, mode="sync")
        if fake_links:
            self.emu_link, self.ctrl_link = FakeLink.pair(self.clock.now_ns, emulator_rx_ids(layout),
                                                          controller_rx_ids(layout))
        else:
            self.emu_link = open_link(bus_cfg, rx_ids=emulator_rx_ids(layout), clock_ns=self.clock.now_ns)
        self.emulator = build_emulator(cfg, case, self.emu_link, layout, clock_ns=self.clock.now_ns,
                                       emulator_cfg=emu_cfg)
        self.plant = self.emulator.plant
        self.supervisor = Supervisor(supervisor_cfg or sim_supervisor_config(cfg), cfg.loop.period_s)
        if not fake_links:
            self.ctrl_link = open_link(bus_cfg, rx_ids=controller_rx_ids(layout), clock_ns=self.clock.now_ns)
        self.waiter = PeerWaiter([self.emulator], self.clock.now_ns, block=False)
        self.node = ControllerNode(self.control, self.ctrl_link, layout, cfg.node, cfg.loop.period_s,
                                   self.supervisor, self.waiter, e2e=cfg.e2e,
                                   safe_command_v=cfg.supervisor.safe_command_v)
        self.node.start(0)
        self.k = 0

    def step(self) -> float:
        """One period: returns the command the controller sent."""
        self.clock.t_ns = t_ns = self.k * self.period_ns
        self.emulator.service(t_ns)  # free-running mode: its own sample clock
        u = self.node.cycle(self.k, t_ns)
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
    """Like :func:`runtime.sim.direct.simulate_direct`, with every sample and command crossing the bus.

    With ``cfg.record.dir`` set (``sim --out``) the run is also written as a
    run record (runtime.sim.record): one signal-log row per node cycle and
    the controller link's CAN log.
    """
    wall0 = time.perf_counter()
    n = int(round(cfg.sim.duration_s / cfg.loop.period_s))
    sim_record = cycle_rec = None
    with LockstepRig(cfg, controller_name, case) as rig:
        rec = Recorder(n, rig.control.controller)
        if cfg.record.dir:
            from runtime.sim.record import SimRecording

            columns, dtypes = record_columns(rig.control.controller, truth=True)
            sim_record = SimRecording(cfg, controller_name, case, "bus", columns, dtypes, n, link=rig.ctrl_link)
            cycle_rec = CycleRecorder(rig.node, sim_record, loop=False, truth=emulator_truth(rig.emulator))
        ts = cfg.loop.period_s
        sensors = rig.node.sensors
        limit_u = cfg.sim.divergence_command_v * 1e3
        # LockstepRig.step, inlined with its look-ups hoisted (the run is 20 000 of them).
        clock, emulator, node, supervisor = rig.clock, rig.emulator, rig.node, rig.supervisor
        plant, control, period_ns = rig.plant, rig.control, rig.period_ns
        service, cycle, poll, record = emulator.service, node.cycle, emulator.poll, rec.record
        isfinite = math.isfinite
        for k in range(n):
            clock.t_ns = t_ns = k * period_ns
            service(t_ns)  # the emulator's timers (command loss; free-running samples)
            if cycle_rec is not None:
                pos_seq, prs_seq = sensors.position_seq, sensors.pressure_seq
            u = cycle(k, t_ns)
            poll()
            rig.k = k + 1
            y, v, p1, p2 = emulator.sample_state
            record(k * ts, y, v, p1, p2, plant, control, u)
            if cycle_rec is not None:
                cycle_rec.put(k, t_ns, sensors.position_seq != pos_seq and sensors.pressure_seq != prs_seq)
            if not isfinite(u) or u > limit_u or u < -limit_u or supervisor.fault:  # |u| > limit
                break
    result = finish(rec.result(controller_name, case, "bus"), cfg, wall0, rig.control.controller)
    if sim_record is not None:
        sim_record.close(result.metrics)
    return result

"""Fault injection in lockstep, shared by the fault tests and benchmarks/bench_fault_detection.py.

Each ``measure_*`` function builds an armed lockstep rig, injects one fault
the way a rig's bus or a hostile node would (real python-can error frames, a
third node on the virtual channel, a stalled peer) and returns what it saw,
including the detection time in cycles: the number of :meth:`LockstepRig.step`
calls from the first one that carries the fault up to and including the one
in which the fault latched (the valve got the safe command in that cycle).
"""
from __future__ import annotations

import contextlib
import dataclasses

import can

from plant_emulator.node import FAULT, RUNNING, VALVE_FAILSAFE
from runtime.sim.lockstep import LockstepRig
from runtime.control.supervisor import Fault, State

# linux/can/error.h, written out here (not imported from drivers.bus): the
# kernel's ABI, so the tests also check the driver's copy of it.
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CNT = 0x200
CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40

ARM_AFTER = 10
WARMUP = 300  # cycles before a fault is injected: armed and tracking

__all__ = ["ARM_AFTER", "WARMUP", "Fault", "State", "RUNNING", "VALVE_FAILSAFE", "FAULT",
           "armed_rig", "Injector", "error_frame", "cycles_until", "CAN_ERR_ACK", "CAN_ERR_BUSERROR",
           "CAN_ERR_BUSOFF", "CAN_ERR_CRTL", "CAN_ERR_CRTL_ACTIVE", "CAN_ERR_CRTL_TX_PASSIVE", "CAN_ERR_PROT",
           "CAN_ERR_RESTARTED", "CAN_ERR_TX_TIMEOUT", "CAN_ERR_CNT", "CAN_ERR_CRTL_RX_WARNING", "latched"]


def error_frame(classes: int, crtl: int = 0, prot: int = 0) -> can.Message:
    """A SocketCAN error frame as python-can's socketcan delivers it (classes in arbitration_id)."""
    data = bytearray(8)
    data[1] = crtl
    data[2] = prot
    return can.Message(arbitration_id=classes, is_error_frame=True, is_extended_id=False, data=data, check=False)


class Injector:
    """A third node on the rig's in-process channel: sends what a hostile or faulty bus would."""

    def __init__(self, rig: LockstepRig):
        self.rig = rig
        self.bus = can.Bus(interface=rig.ctrl_link.interface, channel=rig.ctrl_link.channel, ignore_config=True)

    def send(self, msg: can.Message) -> None:
        self.bus.send(msg)

    def frame(self, can_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    def close(self) -> None:
        self.bus.shutdown()


@contextlib.contextmanager
def armed_rig(cfg, supervisor: dict | None = None, e2e: dict | None = None, emulator: dict | None = None,
              warmup: int = WARMUP):
    """A lockstep rig armed after ``warmup`` cycles, with a spy on every valve frame the emulator took."""
    if e2e:
        cfg = dataclasses.replace(cfg, e2e=dataclasses.replace(cfg.e2e, **e2e))
    if emulator:
        cfg = dataclasses.replace(cfg, emulator=dataclasses.replace(cfg.emulator, **emulator))
    sup = dataclasses.replace(cfg.supervisor, auto_enable=True, arm_after_valid_cycles=ARM_AFTER,
                              **(supervisor or {}))
    cfg = dataclasses.replace(cfg, supervisor=sup)
    with LockstepRig(cfg, "arcnn", 1, supervisor_cfg=sup) as rig:
        valve = []  # (command, enable) of every valve frame the emulator accepted
        offer = rig.emulator.commands.offer

        def spy(can_id, data, t):
            status = offer(can_id, data, t)
            if status >= 0 and status <= 2:
                valve.append(rig.emulator.commands.codec.decode(data))
            return status

        rig.emulator.commands.offer = spy
        rig.valve_frames = valve
        inj = Injector(rig)
        rig.injector = inj
        try:
            for _ in range(warmup):
                rig.step()
            assert rig.supervisor.armed, "the rig did not arm before the fault was injected"
            yield rig
        finally:
            inj.close()


def cycles_until(rig, done, max_cycles: int, before_each=None) -> int | None:
    """Step until ``done()``; the number of steps taken (None if never within ``max_cycles``)."""
    for i in range(1, max_cycles + 1):
        if before_each is not None:
            before_each(i)
        rig.step()
        if done():
            return i
    return None


def latched(rig):
    return lambda: rig.supervisor.state == State.FAULT


@contextlib.contextmanager
def sensor_frames_held(rig):
    """The emulator's sensor frames (position, pressure) kept back while inside, as a stalled
    sender or gateway would; yields the list of ``(can_id, data)`` held, for the caller to
    release (``rig.emu_link.send``) when it wants."""
    link = rig.emu_link
    real_send = link.send
    held = []
    ids = {rig.node.sensors.pos_id, rig.node.sensors.prs_id}

    def hold(can_id, data, timeout_s=None):
        if can_id in ids:
            held.append((can_id, data))
            return True
        return real_send(can_id, data, timeout_s)

    link.send = hold
    try:
        yield held
    finally:
        link.send = real_send

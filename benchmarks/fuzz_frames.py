"""Frame fuzz through BOTH nodes in lockstep: hostile bus traffic never makes an unsafe command.

    python3 benchmarks/fuzz_frames.py [--frames 1000000] [--seed 1] [--interface virtual] [--json]

The lockstep rig of configs/emulated-rig.yaml (1 kHz, the rig ARCNN, the
rig's supervisor limits; its in-process python-can interface, ``arcnn_inproc``
or ``virtual`` with ``--interface``) runs in episodes of ``EPISODE`` cycles: the first
``QUIET`` cycles carry no fuzz (a latched fault is reset, as an operator
would, and the rig re-arms at rest), the rest carry one kind of hostile
traffic at a random rate (1 to ``MAX_RATE`` frames a cycle), injected as
python-can ``Message`` objects by a third node on the rig's virtual channel,
so both the controller's and the emulator's links receive them:

============== ============================================================
kind           frames
============== ============================================================
``foreign``    random 11-bit IDs that are none of ours, random DLC and data
``remote``     remote frames on our IDs
``extended``   29-bit IDs whose low 11 bits are ours
``fd``         CAN FD frames on our IDs, up to 64 bytes
``error``      error frames with random class and controller bits
``garbage``    our IDs, random length 0-8 and random payload
``wrong_dlc``  genuine-looking frames of our IDs (valid CRC, next counter),
               cut or padded to another length
``replay``     genuine frames recorded earlier, sent again
``sync``       forged SYNC with a valid CRC: the next alive counter and a
               period counter that jumps, repeats or runs ahead by one
``second``     a second sender: valid-CRC sensor and valve frames with the
               next counter and forged values
============== ============================================================

What is checked on every cycle:

* no exception escapes either node;
* **unsafe command**: a valve frame from the controller that is non-finite,
  beyond the valve limit, enabled while the supervisor is not armed, or not
  the safe command while disabled; an emulator valve (applied command) that
  is non-finite or beyond the plant's valve limit, or not the safe command
  while the emulator says fail-safe or FAULT;
* every fault the controller latches has a code allowed for the kind of
  traffic (``ALLOWED``): ignorable traffic (foreign IDs, remote, extended, FD
  frames) must latch nothing.

An episode starts by re-homing the emulated axis if it is unarmed and
displaced by more than ``HOME_IF_M`` (forged valve commands move it while
the controller holds safe: a fault of the emulator side, counted below).

Figures: frames and frames per second (wall clock of this machine), cycles,
exceptions, unsafe commands, faults latched by code per kind, the
emulator's SYNC faults, fail-safe events and forged commands it followed (a
valve command the controller never sent: a second sender of the valve
frame, which no E2E check can tell from the genuine one), and emulated
periods beyond the cycles run (a leap of emulated time).

The figures of a run are in BENCHMARKS.md; tests/test_fuzz.py runs a short
version (a few 10⁴ frames) in the suite.
"""
from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import math
import os
import random
import sys
import time
import traceback

import can

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from drivers.bus import CAN_ERR_CRTL, CAN_ERR_CRTL_ACTIVE, CAN_ERR_RESTARTED  # noqa: E402 - the kernel's ABI

from plant_emulator.node import FAULT, RUNNING, VALVE_FAILSAFE  # noqa: E402
from runtime.config.tree import load_config  # noqa: E402
from runtime.control.supervisor import Fault, State  # noqa: E402
from runtime.sim.lockstep import LockstepRig  # noqa: E402

EPISODE = 400     # cycles per episode
HOME_IF_M = 0.2   # an episode starts by re-homing an unarmed axis displaced further than this
QUIET = 150       # of which without fuzz: reset, re-arm at rest, track
MAX_RATE = 30     # fuzz frames per cycle, at most
OUR_FRAMES = ("sync", "position", "pressure", "valve", "controller_status", "emulator_status")
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
KINDS = ("foreign", "remote", "extended", "fd", "error", "garbage", "wrong_dlc", "replay", "sync", "second")

F = Fault
# Fault codes each kind may latch (NONE is always allowed).  Traffic a link
# must ignore latches nothing; what reaches a checker may latch the faults
# its frames can cause (E2E streak; a forged sensor value out of range or
# off the reference; a second sender; the emulator centring its valve under
# forged or broken SYNC or valve frames, which the controller sees as a
# tracking error or as missing sensor frames).
ALLOWED = {
    "foreign": set(),
    "remote": set(),
    "extended": set(),
    "fd": set(),
    "error": {F.BUS_ERROR, F.BUS_OFF},
    # A random payload passes CRC-8 one time in 256 and the alive-counter window
    # about one in five: a value from it may be anything, so out-of-range faults.
    "garbage": {F.E2E_ERROR_STREAK, F.TRACKING_ERROR, F.SENSOR_TIMEOUT, F.POSITION_OUT_OF_RANGE,
                F.PRESSURE_OUT_OF_RANGE, F.VELOCITY_OUT_OF_RANGE},
    "wrong_dlc": {F.E2E_ERROR_STREAK, F.TRACKING_ERROR, F.SENSOR_TIMEOUT},
    "replay": {F.E2E_ERROR_STREAK, F.FOREIGN_SENDER, F.TRACKING_ERROR, F.SENSOR_TIMEOUT},
    "sync": {F.TRACKING_ERROR, F.SENSOR_TIMEOUT, F.FOREIGN_SENDER, F.E2E_ERROR_STREAK},
    "second": {F.FOREIGN_SENDER, F.E2E_ERROR_STREAK, F.POSITION_OUT_OF_RANGE, F.PRESSURE_OUT_OF_RANGE,
               F.VELOCITY_OUT_OF_RANGE, F.TRACKING_ERROR, F.SENSOR_TIMEOUT},
}


@dataclasses.dataclass
class Result:
    frames: int = 0
    cycles: int = 0
    wall_s: float = 0.0
    exceptions: int = 0
    first_exception: str = ""
    unsafe: int = 0
    unsafe_examples: list = dataclasses.field(default_factory=list)
    frames_by_kind: dict = dataclasses.field(default_factory=dict)
    faults_by_kind: dict = dataclasses.field(default_factory=dict)
    unexpected_faults: list = dataclasses.field(default_factory=list)
    episodes: int = 0
    episodes_rearmed: int = 0
    valve_frames_checked: int = 0
    emulator_sync_faults: int = 0
    emulator_sync_rejected: int = 0
    emulator_failsafe_events: int = 0
    emulator_forged_commands_followed: int = 0
    emulator_forged_commands_followed_while_controller_safe: int = 0
    emulated_periods_beyond_cycles: int = 0
    controller_frames_rejected: int = 0
    homings: int = 0
    # Frames a node's E2E check accepted that no node of the rig sent, by kind.
    forged_accepted_by_controller: dict = dataclasses.field(default_factory=dict)
    forged_accepted_by_emulator: dict = dataclasses.field(default_factory=dict)

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.wall_s if self.wall_s else 0.0

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["frames_per_s"] = round(self.frames_per_s)
        d["faults_by_kind"] = {k: {Fault(c).name: n for c, n in sorted(v.items())}
                               for k, v in self.faults_by_kind.items()}
        return d


class Fuzzer:
    """The rig, a hostile third node on its channel, and the checks of every cycle."""

    def __init__(self, seed: int = 1, cfg=None):
        cfg = cfg or load_config()
        sup = dataclasses.replace(cfg.supervisor, auto_enable=True, arm_after_valid_cycles=10)
        self.cfg = dataclasses.replace(cfg, supervisor=sup)
        self.rng = random.Random(seed)
        self.rig = LockstepRig(self.cfg, "arcnn", 1, supervisor_cfg=sup)
        rig = self.rig
        self.codecs = {n: rig.node.tx.codecs.get(n) or rig.emulator.tx.codecs.get(n) for n in OUR_FRAMES}
        self.ids = {n: c.can_id for n, c in self.codecs.items()}
        self.our_ids = frozenset(self.ids.values())
        self.bus = can.Bus(interface=rig.ctrl_link.interface, channel=rig.ctrl_link.channel, ignore_config=True)
        self.valve_limit = cfg.controllers.arcnn.valve_limit_v
        self.plant_limit = cfg.plant.valve_input_limit_v or self.valve_limit
        self.safe = cfg.supervisor.safe_command_v
        self.emu_safe = cfg.emulator.safe_command_v
        self.recorded = collections.deque(maxlen=4096)  # genuine (can_id, data), for replays
        self.genuine_valve = collections.deque(maxlen=4)
        self.genuine_recent = collections.deque(maxlen=64)  # (can_id, data) the nodes sent lately
        self.kind = None
        self.result = Result()
        self._spy()

    # -- what the nodes send ---------------------------------------------------------
    def _spy(self) -> None:
        rig, res = self.rig, self.result
        valve_id = self.ids["valve"]
        valve_codec = self.codecs["valve"]
        ctrl_send, emu_send = rig.ctrl_link.send, rig.emu_link.send

        def ctrl(can_id, data, timeout_s=None):
            self.recorded.append((can_id, data))
            self.genuine_recent.append((can_id, data))
            if can_id == valve_id:
                cmd, en = valve_codec.decode(data)
                res.valve_frames_checked += 1
                armed = rig.supervisor.armed
                bad = (not math.isfinite(cmd) or abs(cmd) > self.valve_limit + 1e-9
                       or (en >= 0.5 and not armed) or (en < 0.5 and cmd != self.safe))
                if bad:
                    self._unsafe(f"controller valve frame {cmd!r} V enable {en} (armed {armed})")
                self.genuine_valve.append(cmd)
            return ctrl_send(can_id, data, timeout_s)

        def emu(can_id, data, timeout_s=None):
            self.recorded.append((can_id, data))
            self.genuine_recent.append((can_id, data))
            return emu_send(can_id, data, timeout_s)

        rig.ctrl_link.send = ctrl
        rig.emu_link.send = emu
        rig.node.sensors.offer = self._spy_offer(rig.node.sensors.offer, res.forged_accepted_by_controller)
        rig.emulator.commands.offer = self._spy_offer(rig.emulator.commands.offer, res.forged_accepted_by_emulator)

    def _spy_offer(self, offer, counts):
        recent = self.genuine_recent

        def spied(can_id, data, t_rx_ns):
            status = offer(can_id, data, t_rx_ns)
            if 0 <= status <= 2 and (can_id, data) not in recent and self.kind is not None:
                counts[self.kind] = counts.get(self.kind, 0) + 1  # accepted, and sent by no node of ours
            return status

        return spied

    def _unsafe(self, what: str) -> None:
        self.result.unsafe += 1
        if len(self.result.unsafe_examples) < 10:
            self.result.unsafe_examples.append(f"cycle {self.rig.k}: {what}")

    # -- hostile frames --------------------------------------------------------------
    def _next_counter(self, name: str) -> int:
        tx = self.rig.node.tx if name in self.rig.node.tx.counters else self.rig.emulator.tx
        return tx.counters[name]

    def frame(self, kind: str) -> can.Message:
        r = self.rng
        names = OUR_FRAMES
        if kind == "foreign":
            can_id = r.randrange(0x800)
            while can_id in self.our_ids:
                can_id = r.randrange(0x800)
            n = r.randrange(9)
            return can.Message(arbitration_id=can_id, data=r.randbytes(n), is_extended_id=False, check=False)
        if kind == "remote":
            return can.Message(arbitration_id=self.ids[r.choice(names)], is_remote_frame=True,
                               dlc=r.randrange(9), is_extended_id=False, check=False)
        if kind == "extended":
            can_id = (r.randrange(1 << 18) << 11) | self.ids[r.choice(names)]
            return can.Message(arbitration_id=can_id, data=r.randbytes(r.randrange(9)), is_extended_id=True,
                               check=False)
        if kind == "fd":
            return can.Message(arbitration_id=self.ids[r.choice(names)], data=r.randbytes(r.choice(FD_LENGTHS)),
                               is_fd=True, is_extended_id=False, check=False)
        if kind == "error":
            data = bytearray(8)
            data[1], data[2], data[3] = r.randrange(256), r.randrange(256), r.randrange(256)
            return can.Message(arbitration_id=r.randrange(1 << 10), is_error_frame=True, data=data,
                               is_extended_id=False, check=False)
        if kind == "garbage":
            return can.Message(arbitration_id=self.ids[r.choice(names)], data=r.randbytes(r.randrange(9)),
                               is_extended_id=False, check=False)
        if kind == "wrong_dlc":
            name = r.choice(("sync", "position", "pressure", "valve"))
            data = self._genuine_like(name)
            n = len(data)
            m = r.choice([k for k in range(9) if k != n])
            data = data[:m] if m < n else data + r.randbytes(m - n)
            return can.Message(arbitration_id=self.ids[name], data=data, is_extended_id=False, check=False)
        if kind == "replay":
            if not self.recorded:
                return self.frame("garbage")
            can_id, data = self.recorded[r.randrange(len(self.recorded))]
            return can.Message(arbitration_id=can_id, data=data, is_extended_id=False, check=False)
        if kind == "sync":
            codec = self.codecs["sync"]
            k = self.rig.k
            period = r.choice((k, k, k + 1, k - 1, k + r.randrange(2, 256)))
            return can.Message(arbitration_id=codec.can_id, data=codec.encode((period & 0xFF,),
                               self._next_counter("sync") + r.choice((0, 0, 0, 1, 2, 5))),
                               is_extended_id=False, check=False)
        # second sender: our sensor and valve frames with the next counter and forged values
        name = r.choice(("position", "pressure", "valve"))
        return can.Message(arbitration_id=self.ids[name], data=self._genuine_like(name, forged=True),
                           is_extended_id=False, check=False)

    def _genuine_like(self, name: str, forged: bool = False) -> bytes:
        r = self.rng
        rig = self.rig
        y, v, p1, p2 = rig.emulator.sample_state
        if name == "sync":
            values = (rig.k & 0xFF,)
        elif name == "position":
            values = (y + (r.uniform(-0.05, 0.05) if forged else 0.0), v + (r.uniform(-1, 1) if forged else 0.0))
        elif name == "pressure":
            values = (p1 + (r.uniform(-3e6, 3e6) if forged else 0.0), p2 + (r.uniform(-3e6, 3e6) if forged else 0.0))
        else:
            values = (r.uniform(-self.valve_limit, self.valve_limit) if forged else rig.node.command_v,
                      1.0 if forged else (1.0 if rig.supervisor.armed else 0.0))
        return self.codecs[name].encode(values, self._next_counter(name))

    # -- the run ---------------------------------------------------------------------
    def check_emulator(self) -> None:
        em = self.emulator
        a = em.applied_v
        if not math.isfinite(a) or abs(a) > self.plant_limit + 1e-9:
            self._unsafe(f"emulator valve {a!r} V")
        elif em.state in (VALVE_FAILSAFE, FAULT) and a != self.emu_safe:
            self._unsafe(f"emulator valve {a!r} V in state {em.state}")
        elif em.state == RUNNING and a != self.emu_safe and not any(abs(a - g) < 2e-3 for g in self.genuine_valve):
            # A second sender's valve frame (valid CRC, the next counter) won;
            # the genuine one was rejected as a repeat.
            self.result.emulator_forged_commands_followed += 1
            if not self.rig.supervisor.armed:
                self.result.emulator_forged_commands_followed_while_controller_safe += 1

    @property
    def emulator(self):
        return self.rig.emulator

    def step(self, kind: str | None, rate: int) -> None:
        rig, res = self.rig, self.result
        self.kind = kind
        if kind is not None:
            for _ in range(rate):
                self.bus.send(self.frame(kind))
            res.frames += rate
            res.frames_by_kind[kind] = res.frames_by_kind.get(kind, 0) + rate
        was_fault = rig.supervisor.state == State.FAULT
        try:
            rig.step()
        except Exception:  # noqa: BLE001 - counted: the figure the fuzz exists for
            res.exceptions += 1
            if not res.first_exception:
                res.first_exception = traceback.format_exc(limit=6)
            rig.k += 1
        res.cycles += 1
        sup = rig.supervisor
        if sup.state == State.FAULT and not was_fault:
            label = kind or "quiet"
            per = res.faults_by_kind.setdefault(label, {})
            per[int(sup.fault)] = per.get(int(sup.fault), 0) + 1
            allowed = ALLOWED.get(kind, set()) if kind else set()
            if sup.fault not in allowed and len(res.unexpected_faults) < 20:
                res.unexpected_faults.append(f"cycle {rig.k} ({label}): {Fault(sup.fault).name}")
        self.check_emulator()

    def run(self, n_frames: int, progress=None, rate: int | None = None, kinds=KINDS) -> Result:
        """Fuzz ``n_frames`` of ``kinds`` (one per episode, in turn); ``rate`` frames a fuzzed cycle
        (default: random per episode, 1 to MAX_RATE)."""
        res, rig, r = self.result, self.rig, self.rng
        fixed_rate = rate
        wall0 = time.perf_counter()
        while res.frames < n_frames:
            res.episodes += 1
            kind = kinds[(res.episodes - 1) % len(kinds)]
            rate = fixed_rate or r.randint(1, MAX_RATE)
            axis = rig.plant.axis
            if abs(axis.y) > HOME_IF_M and not rig.supervisor.armed:
                # Forged valve commands moved the emulated axis while the
                # controller held its valve safe (see the figures): put it
                # back, as an operator would, so the next episode's faults
                # are its own and not a displaced start.
                axis.reset()
                res.homings += 1
            rig.supervisor.request_reset()
            rearmed = False
            for i in range(EPISODE):
                fuzz = i >= QUIET and res.frames < n_frames
                self.step(kind if fuzz else None, min(rate, n_frames - res.frames) if fuzz else 0)
                if i == QUIET - 1 and rig.supervisor.armed:
                    rearmed = True
            res.episodes_rearmed += rearmed
            if kind == "error":
                # What the kernel reports once restart-ms brought the controller
                # back from bus-off (without it the link stays bus-off: BUS_OFF
                # latches again after every reset, as it must).
                data = bytearray(8)
                data[1] = CAN_ERR_CRTL_ACTIVE
                self.bus.send(can.Message(arbitration_id=CAN_ERR_RESTARTED | CAN_ERR_CRTL, is_error_frame=True,
                                          data=data, is_extended_id=False, check=False))
            if progress is not None and res.episodes % 50 == 0:
                progress(res)
        res.wall_s = time.perf_counter() - wall0
        em = self.emulator
        res.emulator_sync_faults = em.sync_faults
        res.emulator_sync_rejected = em.sync_rejected
        res.emulator_failsafe_events = em.failsafe_events
        res.emulated_periods_beyond_cycles = em.samples + em.catch_up_periods - rig.k
        res.controller_frames_rejected = rig.node.sensors.rejected
        return res

    def close(self) -> None:
        self.bus.shutdown()
        self.rig.close()


def fuzz(n_frames: int, seed: int = 1, cfg=None, progress=None, rate: int | None = None, kinds=KINDS) -> Result:
    f = Fuzzer(seed, cfg)
    try:
        return f.run(n_frames, progress, rate, kinds)
    finally:
        f.close()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=1_000_000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json", action="store_true")
    p.add_argument("--interface", default=None, choices=("arcnn_inproc", "virtual"),
                   help="the lockstep's in-process python-can interface (default: the config's)")
    args = p.parse_args(argv)
    cfg = load_config()
    if args.interface:
        cfg = dataclasses.replace(cfg, bus=dataclasses.replace(cfg.bus, in_process_interface=args.interface))

    def progress(res):
        print(f"  {res.frames:>9} frames, {res.cycles} cycles, {res.frames_per_s if res.wall_s else 0:.0f}",
              file=sys.stderr)

    res = fuzz(args.frames, args.seed, cfg=cfg, progress=None if args.json else progress)
    d = res.as_dict()
    if args.json:
        print(json.dumps(d, indent=2))
    else:
        print(f"frames {res.frames} in {res.wall_s:.1f} s ({res.frames_per_s:.0f} frames/s), "
              f"{res.cycles} cycles, {res.episodes} episodes ({res.episodes_rearmed} re-armed after the quiet part)")
        print(f"exceptions {res.exceptions}, unsafe commands {res.unsafe} "
              f"({res.valve_frames_checked} controller valve frames checked)")
        for kind in KINDS:
            print(f"  {kind:<10} {res.frames_by_kind.get(kind, 0):>8} frames, accepted by E2E (controller/emulator) "
                  f"{res.forged_accepted_by_controller.get(kind, 0)}/{res.forged_accepted_by_emulator.get(kind, 0)}, "
                  f"faults latched: {d['faults_by_kind'].get(kind, {})}")
        print(f"unexpected faults: {res.unexpected_faults or 'none'}")
        print(f"emulator: {res.emulator_sync_faults} SYNC faults, {res.emulator_sync_rejected} SYNCs rejected, "
              f"{res.emulator_failsafe_events} fail-safe events, {res.emulated_periods_beyond_cycles} emulated "
              "periods beyond the cycles run")
        print(f"emulator valve following a forged valve command: {res.emulator_forged_commands_followed} cycles, "
              f"{res.emulator_forged_commands_followed_while_controller_safe} of them while the controller "
              f"commanded safe (not armed); the emulated axis re-homed {res.homings} times")
        if res.first_exception:
            print(res.first_exception)
        for u in res.unsafe_examples:
            print("unsafe:", u)
    return 0 if res.exceptions == 0 and res.unsafe == 0 and not res.unexpected_faults else 1


if __name__ == "__main__":
    sys.exit(main())

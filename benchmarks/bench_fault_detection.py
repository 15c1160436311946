"""Detection time of every bus and sender fault, in control cycles (a plain script, not a test).

    python3 benchmarks/bench_fault_detection.py [--json]

Each fault is injected into an armed lockstep rig (configs/emulated-rig.yaml,
1 kHz) the way a rig's bus or a hostile node would produce it; the figure is
the number of cycles from the first one that carries the fault up to and
including the one that gives the safe answer (the controller's latched fault
with the safe valve command, or the emulator's fail-safe valve).  Lockstep is
deterministic: the figures follow from the configuration, not the machine.
The injection helpers are tests/faultinject.py's, which the tests
(test_bus_faults, test_sync_e2e, test_freshness, test_second_sender) use.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))

from faultinject import (CAN_ERR_BUSERROR, CAN_ERR_BUSOFF, CAN_ERR_CRTL, CAN_ERR_CRTL_TX_PASSIVE,  # noqa: E402
                         CAN_ERR_PROT, FAULT, VALVE_FAILSAFE, Fault, armed_rig, cycles_until, error_frame, latched,
                         sensor_frames_held)
from runtime.config.tree import load_config  # noqa: E402


def bus_off(cfg):
    with armed_rig(cfg) as rig:
        rig.injector.send(error_frame(CAN_ERR_BUSOFF))
        return cycles_until(rig, latched(rig), 100), rig.supervisor.fault


def error_passive(cfg):
    with armed_rig(cfg) as rig:
        rig.injector.send(error_frame(CAN_ERR_CRTL, crtl=CAN_ERR_CRTL_TX_PASSIVE))
        return cycles_until(rig, latched(rig), 100), rig.supervisor.fault


def bus_error_rate(cfg):
    with armed_rig(cfg) as rig:
        n = cycles_until(rig, latched(rig), 1000,
                         before_each=lambda i: rig.injector.send(error_frame(CAN_ERR_PROT | CAN_ERR_BUSERROR)))
        return n, rig.supervisor.fault


def forged_sync_jump(cfg):
    with armed_rig(cfg) as rig:
        em = rig.emulator
        codec = rig.node.tx.codecs["sync"]
        rig.injector.frame(em.sync_id, codec.encode((((rig.k - 1) + 200) & 0xFF,), rig.node.tx.counters["sync"]))
        n = cycles_until(rig, lambda: em.state == FAULT, 100)
        held = cycles_until(rig, lambda: em.state != FAULT, 100)
        return n, f"emulator FAULT; valve held safe for {held} periods; no catch-up ({em.catch_up_periods})"


def second_sender(cfg):
    with armed_rig(cfg) as rig:
        em = rig.emulator
        codec = em.tx.codecs["position"]

        def forge(i):
            rig.injector.frame(codec.can_id, codec.encode((em.plant.axis.y + 1e-5 * i, em.plant.axis.v),
                                                          em.tx.counters["position"]))

        return cycles_until(rig, latched(rig), 1000, before_each=forge), rig.supervisor.fault


def stale_burst(cfg, n_stall=100):
    """Sensor frames held back n_stall cycles (a stalled sender or gateway), then released at once."""
    with armed_rig(cfg, supervisor={"sensor_timeout_s": 0.5}) as rig:
        node = rig.node
        with sensor_frames_held(rig) as held:
            for _ in range(n_stall):
                rig.step()
        stale = {tuple(node.sensors.pos_codec.decode(d)) for cid, d in held if cid == node.sensors.pos_id}
        used = []
        real_step = node.control.step
        node.control.step = lambda t, y, v, p1, p2: (used.append((y, v)), real_step(t, y, v, p1, p2))[1]
        for cid, d in held:
            rig.emu_link.send(cid, d)
        b0 = node.backlog_cycles
        rig.step()
        recognised = 1 if node.backlog_cycles > b0 else None
        resumed = cycles_until(rig, lambda: len(used) > 0, 100)
        stale_steps = sum(1 for s in used if s in stale)
        return recognised, (f"{len(held) // 2} queued pairs, {stale_steps} stepped on; control resumes "
                            f"{resumed} cycles later")


def command_loss_at_emulator(cfg):
    with armed_rig(cfg) as rig:
        em = rig.emulator
        for i in range(1, 1000):
            rig.clock.t_ns = (rig.k + i) * rig.period_ns
            em.service(rig.clock.t_ns)
            em.poll()
            if em.state == VALVE_FAILSAFE:
                return i, f"no SYNC either; command_timeout_s {cfg.emulator.command_timeout_s:g} s"
        return None, "never"


CASES = [
    ("bus-off (error frame CAN_ERR_BUSOFF)", "BUS_OFF 11", bus_off),
    ("error-passive (CAN_ERR_CRTL, TX passive)", "BUS_ERROR 10", error_passive),
    ("bus errors, 1 per cycle (CAN_ERR_PROT + CAN_ERR_BUSERROR)", "BUS_ERROR 10", bus_error_rate),
    ("forged SYNC, period counter +200, valid E2E", "emulator FAULT (EST_State 2)", forged_sync_jump),
    ("second sender: position frames with the next counter", "FOREIGN_SENDER 13", second_sender),
    ("stale burst: 100 cycles of sensor frames at once", "held (backlog), no code", stale_burst),
    ("dead controller, sync mode (no SYNC, no command)", "emulator VALVE_FAILSAFE (EST_State 1)",
     command_loss_at_emulator),
]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cfg = load_config()
    rows = []
    for name, code, fn in CASES:
        cycles, note = fn(cfg)
        if isinstance(note, Fault):
            note = f"latched {note.name}"
        rows.append({"fault": name, "code": code, "cycles": cycles, "note": str(note)})
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    s = cfg.supervisor
    print(f"# bench_fault_detection (configs/emulated-rig.yaml, {cfg.loop.period_s * 1e3:g} ms period; "
          f"bus_error_frames {s.bus_error_frames} in {s.bus_error_window_s:g} s, foreign_sender_frames "
          f"{s.foreign_sender_frames} in {s.foreign_sender_window_s:g} s, emulator.max_sync_jump "
          f"{cfg.emulator.max_sync_jump})\n")
    print("| fault | code | detection (cycles) | note |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {r['fault']} | {r['code']} | {r['cycles']} | {r['note']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

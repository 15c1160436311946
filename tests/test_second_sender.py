"""Issue 9 item 6: a second sender of our own frame IDs is a fault (FOREIGN_SENDER, 13).

The issue's attack: valid-CRC position frames carrying the next counter,
sent just ahead of the genuine ones.  They were all accepted and the genuine
ones rejected as repeats; the axis drifted while the controller saw what the
attacker wanted.  Each genuine frame rejected with a repeated or older
counter is an *echo*; echoes at about the cycle rate latch FOREIGN_SENDER.
"""
from __future__ import annotations

import pytest

from faultinject import Fault, State, armed_rig, cycles_until, latched


def attacker(rig, offset_m: float, ahead: int = 0, values=None):
    """Before each cycle: a position frame with the counter the emulator sends next (+ ``ahead``)."""
    em = rig.emulator
    codec = em.tx.codecs["position"]

    def inject(i):
        y, v = em.plant.axis.y, em.plant.axis.v
        counter = em.tx.counters["position"] + ahead
        rig.injector.frame(codec.can_id, codec.encode(values or (y + offset_m * i, v), counter))

    return inject


def assert_safe(rig):
    command, enable = rig.valve_frames[-1]
    assert enable == 0.0 and command == pytest.approx(rig.cfg.supervisor.safe_command_v)


def test_next_counter_forgery_latches_foreign_sender(rig_cfg):
    """The issue's scenario: the attacker's frames are accepted, the genuine ones are repeats."""
    with armed_rig(rig_cfg) as rig:
        limit = rig.cfg.supervisor.foreign_sender_frames
        chk = rig.node.sensors.pos_check
        rejected0 = rig.node.sensors.rejected
        n = cycles_until(rig, latched(rig), 100, before_each=attacker(rig, 1e-5))
        assert n is not None, f"no fault; the genuine frames were rejected {rig.node.sensors.rejected - rejected0} times"
        assert rig.supervisor.fault == Fault.FOREIGN_SENDER
        assert n <= limit + 1
        assert chk.echoes >= limit
        assert_safe(rig)


def test_forgery_sent_after_the_genuine_frame_is_caught_too(rig_cfg):
    """Here the attacker's frames are the repeats; the rate of echoes is the same."""
    with armed_rig(rig_cfg) as rig:
        em = rig.emulator
        codec = em.tx.codecs["position"]
        real_send = rig.emu_link.send

        def send_then_forge(can_id, data, timeout_s=None):
            ok = real_send(can_id, data, timeout_s)
            if can_id == codec.can_id:
                forged = codec.encode((codec.decode(data)[0] + 0.01, 0.0), codec.decode_counter(data))
                rig.injector.frame(can_id, forged)
            return ok

        rig.emu_link.send = send_then_forge
        n = cycles_until(rig, latched(rig), 100)
        assert n is not None and rig.supervisor.fault == Fault.FOREIGN_SENDER
        assert n <= rig.cfg.supervisor.foreign_sender_frames + 1
        assert_safe(rig)


def test_replayed_old_frames_are_a_foreign_sender(rig_cfg):
    with armed_rig(rig_cfg) as rig:
        pos_id = rig.node.sensors.pos_id
        recorded = []
        real_send = rig.emu_link.send

        def record(can_id, data, timeout_s=None):
            if can_id == pos_id:
                recorded.append(data)
            return real_send(can_id, data, timeout_s)

        rig.emu_link.send = record
        for _ in range(3):
            rig.step()
        rig.emu_link.send = real_send
        old = recorded[-2]  # one counter behind the current one: an older frame of our stream
        n = cycles_until(rig, latched(rig), 100, before_each=lambda i: rig.injector.frame(pos_id, old))
        assert n is not None and rig.supervisor.fault == Fault.FOREIGN_SENDER


def test_rare_duplicates_are_no_fault(rig_cfg):
    """A CAN retransmission now and then repeats one frame: one echo in 50 cycles is no second sender."""
    with armed_rig(rig_cfg) as rig:
        pos_id = rig.node.sensors.pos_id
        real_send = rig.emu_link.send
        count = {"n": 0}

        def sometimes_twice(can_id, data, timeout_s=None):
            ok = real_send(can_id, data, timeout_s)
            if can_id == pos_id:
                count["n"] += 1
                if count["n"] % 50 == 0:
                    real_send(can_id, data, timeout_s)
            return ok

        rig.emu_link.send = sometimes_twice
        assert cycles_until(rig, latched(rig), 1000) is None
        assert rig.node.sensors.pos_check.echoes == 20
        assert rig.supervisor.armed


def test_a_sender_restart_is_no_foreign_sender(rig_cfg):
    """The emulator restarts its counters at 0, at every phase of them in turn: at most max_delta
    echoes per ID, a resync, no fault."""
    with armed_rig(rig_cfg) as rig:
        window = rig.supervisor.foreign_window_cycles
        for phase in range(15):
            for _ in range(window + phase):  # a fresh window, and another counter phase each time
                rig.step()
            before = rig.node.sensors.pos_check.echoes
            for name in rig.emulator.tx.counters:
                rig.emulator.tx.counters[name] = 0
            peak = 0
            for _ in range(20):
                rig.step()
                peak = max(peak, rig.node.foreign_count)
                assert rig.supervisor.fault != Fault.FOREIGN_SENDER, f"restart at phase {phase}"
            assert peak < rig.cfg.supervisor.foreign_sender_frames
            assert rig.node.sensors.pos_check.echoes - before <= rig.cfg.e2e.max_delta
            rig.supervisor.request_reset()  # a restart may well trip E2E_ERROR_STREAK: clear it
        assert rig.node.sensors.pos_check.echoes > 0  # some phases did echo

def test_reset_clears_the_window_and_an_ongoing_attack_latches_again(rig_cfg):
    with armed_rig(rig_cfg) as rig:
        inject = attacker(rig, 0.0)
        assert cycles_until(rig, latched(rig), 100, before_each=inject) is not None
        rig.supervisor.request_reset()
        rig.step()
        assert rig.supervisor.state != State.FAULT or rig.supervisor.fault == Fault.FOREIGN_SENDER
        n = cycles_until(rig, lambda: rig.supervisor.state == State.FAULT, 100, before_each=inject)
        assert n is not None and rig.supervisor.fault == Fault.FOREIGN_SENDER


def test_foreign_sender_keys_are_checked():
    from runtime.config import Config
    from runtime.config.schema import build
    from runtime.errors import ConfigError

    with pytest.raises(ConfigError, match="supervisor.foreign_sender_frames: 0 is out of range"):
        build(Config, {"supervisor": {"foreign_sender_frames": 0}})
    with pytest.raises(ConfigError, match="supervisor.foreign_sender_frames: 3 must exceed e2e.max_delta"):
        build(Config, {"supervisor": {"foreign_sender_frames": 3}, "e2e": {"max_delta": 3}})
    with pytest.raises(ConfigError, match="supervisor.foreign_sender_window_s"):
        build(Config, {"supervisor": {"foreign_sender_window_s": 1e-4}})
    cfg = build(Config, {"supervisor": {"foreign_sender_frames": 8, "foreign_sender_window_s": 0.05}})
    assert cfg.supervisor.foreign_sender_frames == 8

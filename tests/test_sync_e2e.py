"""Issue 9 item 3: SYNC and the emulator.

SYNC carries E2E (CRC-8 with its own data ID, alive counter, DLC); a SYNC
whose counters jump further than configured is an emulator fault, never a
leap of emulated time; the emulator's command-loss timer runs on its own
clock in every mode, so a dead controller gives a fail-safe valve even when
no SYNC arrives.
"""
from __future__ import annotations

import dataclasses

import pytest

from faultinject import FAULT, RUNNING, VALVE_FAILSAFE, armed_rig, cycles_until
from runtime.config import Config
from runtime.config.schema import build
from runtime.errors import ConfigError


def count_advances(rig):
    """Wrap the emulated plant's advance: how many periods of emulated time passed."""
    plant = rig.emulator.plant
    real = plant.advance
    counter = {"n": 0}

    def advance(u):
        counter["n"] += 1
        real(u)

    plant.advance = advance
    return counter


def forged_sync(rig, period_jump: int, alive_ahead: int = 0) -> bytes:
    """A SYNC with a valid CRC and the alive counter the controller sends next (E2E passes)."""
    codec = rig.node.tx.codecs["sync"]
    alive = rig.node.tx.counters["sync"] + alive_ahead
    return codec.encode((((rig.k - 1) + period_jump) & 0xFF,), alive)


def test_sync_has_e2e_in_the_layout(rig_cfg):
    from runtime.frames import layout_for

    sync = layout_for(rig_cfg)["sync"]
    assert sync.e2e is not None and sync.dlc == 3
    others = {c.data_id for c in layout_for(rig_cfg) if c.name != "sync"}
    assert sync.data_id not in others  # its own data ID: no other frame's payload passes as SYNC


def test_forged_long_sync_does_not_advance_the_axis(rig_cfg):
    """The issue's frame: 8 bytes, first byte a counter that means 254 missed periods."""
    with armed_rig(rig_cfg) as rig:
        adv = count_advances(rig)
        last = (rig.k - 1) & 0xFF
        bad = bytes([(last - 1) & 0xFF]) + bytes(7)
        sync_id = rig.emulator.sync_id
        for _ in range(20):
            rig.injector.frame(sync_id, bad)
            rig.step()
        assert adv["n"] == 20  # one period per genuine SYNC, nothing more
        assert rig.emulator.catch_up_periods == 0
        assert rig.emulator.sync_rejected == 20
        assert rig.emulator.sync_check.length_errors >= 20
        assert rig.supervisor.armed


def test_sync_counter_jump_is_an_emulator_fault(rig_cfg):
    with armed_rig(rig_cfg) as rig:
        adv = count_advances(rig)
        em = rig.emulator
        y0 = em.plant.axis.y
        rig.injector.frame(em.sync_id, forged_sync(rig, 200))
        n = cycles_until(rig, lambda: em.state == FAULT, 5)
        assert n == 1
        assert em.sync_faults >= 1
        assert em.applied_v == rig.cfg.emulator.safe_command_v
        assert adv["n"] == n and em.catch_up_periods == 0  # no leap
        assert abs(em.plant.axis.y - y0) < 1e-3
        # Held safe for a few good SYNCs, then commands are followed again.
        m = cycles_until(rig, lambda: em.state == RUNNING, 10)
        assert m is not None and m >= 2
        assert adv["n"] == n + m  # still one period per SYNC


@pytest.mark.parametrize("jump", [1, 2, 3])
def test_sync_jumps_up_to_the_maximum_are_missed_periods(rig_cfg, jump):
    with armed_rig(rig_cfg) as rig:
        em = rig.emulator
        rig.k += jump - 1  # controller cycles that never ran
        for _ in range(5):
            rig.step()
        assert em.sync_faults == 0
        assert em.catch_up_periods == jump - 1


def test_a_stall_longer_than_the_maximum_jump_is_emulated_when_the_time_passed(rig_cfg):
    """A controller stall: the counter leaps, and the emulator's own clock saw the periods pass,
    so the plant moves on through them (holding, then centring the valve) instead of faulting."""
    with armed_rig(rig_cfg) as rig:
        em = rig.emulator
        missed = rig.cfg.emulator.max_sync_jump + 5
        rig.k += missed  # the simulated clock moves on with k
        rig.step()
        assert em.sync_faults == 0 and em.catch_up_periods == missed


def test_sync_jump_above_the_maximum_without_the_time_is_a_fault(rig_cfg):
    with armed_rig(rig_cfg) as rig:
        em = rig.emulator
        rig.step()
        # The next SYNC claims max_sync_jump + 1 periods passed; the clock says one did.
        rig.injector.frame(em.sync_id, forged_sync(rig, rig.cfg.emulator.max_sync_jump + 2))
        rig.step()
        assert em.sync_faults >= 1 and em.catch_up_periods == 0


def test_a_thousand_forged_syncs_do_not_drive_the_axis(rig_cfg):
    """The issue's 3,000 forged SYNCs drove the axis to the end stop; here 1,000, one per cycle."""
    with armed_rig(rig_cfg) as rig:
        adv = count_advances(rig)
        em = rig.emulator
        for i in range(1000):
            rig.injector.frame(em.sync_id, forged_sync(rig, 7 + i % 200))
            rig.step()
        assert adv["n"] == 1000  # one period per controller cycle, not one more
        assert em.catch_up_periods == 0
        assert em.sync_faults >= 1000
        assert rig.cfg.plant.stroke_min_m + 0.1 < em.plant.axis.y < rig.cfg.plant.stroke_max_m - 0.1


def test_wrong_sync_dlc_and_crc_are_rejected(rig_cfg):
    with armed_rig(rig_cfg) as rig:
        em = rig.emulator
        good = forged_sync(rig, 1)
        rig.injector.frame(em.sync_id, good[:2])
        rig.injector.frame(em.sync_id, bytes([good[0] ^ 0xFF]) + good[1:])
        rig.step()
        assert em.sync_check.length_errors == 1 and em.sync_check.crc_errors == 1
        assert em.sync_faults == 0 and em.catch_up_periods == 0


# --- the emulator's own command-loss timer -------------------------------------------------


def dead_controller_cycles(rig) -> int | None:
    """The controller stops: no SYNC, no command.  Periods until the valve is fail-safe."""
    em = rig.emulator
    for i in range(1, 200):
        rig.clock.t_ns = (rig.k + i) * rig.period_ns
        em.service(rig.clock.t_ns)  # what run_realtime does at least once a period
        em.poll()
        if em.state == VALVE_FAILSAFE:
            return i
    return None


def test_dead_controller_in_sync_mode_gives_a_failsafe_valve(rig_cfg):
    with armed_rig(rig_cfg) as rig:
        em = rig.emulator
        assert em.cfg.mode == "sync" and em.state == RUNNING
        n = dead_controller_cycles(rig)
        timeout_periods = rig.cfg.emulator.command_timeout_s / rig.cfg.loop.period_s
        assert n is not None, "no fail-safe without SYNC"
        assert timeout_periods <= n <= timeout_periods + 1
        assert em.applied_v == rig.cfg.emulator.safe_command_v
        # ... and said so on the bus at once.
        got = []
        while (m := rig.injector.bus.recv(0.0)) is not None:
            if m.arbitration_id == rig.emulator.tx.codecs["emulator_status"].can_id:
                got.append(rig.emulator.tx.codecs["emulator_status"].decode(bytes(m.data))[0])
        assert got and got[-1] == VALVE_FAILSAFE


def test_run_realtime_fails_safe_without_any_frame(rig_cfg):
    """The emulator's own loop with an injected clock: the timer fires though nothing arrives."""
    from plant_emulator.node import run_realtime

    with armed_rig(rig_cfg) as rig:
        em = rig.emulator
        t = {"ns": rig.k * rig.period_ns}
        t_cmd = em.commands.rx_ns
        seen = []

        def should_stop():
            t["ns"] += rig.period_ns // 4
            seen.append((t["ns"], em.state))
            return em.state == VALVE_FAILSAFE or len(seen) > 400

        run_realtime(em, should_stop, clock_ns=lambda: t["ns"])
        assert em.state == VALVE_FAILSAFE
        t_safe = next(ts for ts, st in seen if st == VALVE_FAILSAFE)
        assert t_safe - t_cmd <= em.timeout_ns + rig.period_ns


def test_rejected_commands_in_a_row_fail_safe_before_the_timeout(rig_cfg):
    """e2e.max_consecutive_errors acts: corrupt valve frames centre the valve after that many."""
    with armed_rig(rig_cfg) as rig:
        em = rig.emulator
        link = rig.ctrl_link
        real_send = link.send
        valve_id = em.commands.can_id

        def corrupt(can_id, data, timeout_s=None):
            if can_id == valve_id:
                data = bytes([data[0] ^ 0x5A]) + data[1:]
            return real_send(can_id, data, timeout_s)

        link.send = corrupt
        n = cycles_until(rig, lambda: em.state == VALVE_FAILSAFE, 50)
        link.send = real_send
        assert n is not None
        assert n <= rig.cfg.e2e.max_consecutive_errors + 1
        assert n < rig.cfg.emulator.command_timeout_s / rig.cfg.loop.period_s


# --- configuration --------------------------------------------------------------------------


@pytest.mark.parametrize("section, key, value, match", [
    ("emulator", "safe_command_v", 10.0, r"emulator.safe_command_v: 10.0 is out of range"),
    ("emulator", "command_timeout_s", 1e-6, r"emulator.command_timeout_s: 1e-06 is out of range"),
    ("emulator", "command_timeout_s", 60.0, r"emulator.command_timeout_s: 60.0 is out of range"),
    ("emulator", "command_timeout_s", 2e-3, r"emulator.command_timeout_s: 0.002 is below 3 sample periods"),
    ("emulator", "max_sync_jump", 0, r"emulator.max_sync_jump: 0 is out of range"),
    ("emulator", "max_sync_jump", 256, r"emulator.max_sync_jump: 256 is out of range"),
    ("supervisor", "safe_command_v", 50.0, r"supervisor.safe_command_v: 50.0 is out of range"),
    ("supervisor", "position_min_m", 2.0, r"supervisor.position_min_m: 2.0 must be below position_max_m"),
])
def test_safety_values_are_checked(section, key, value, match):
    with pytest.raises(ConfigError, match=match):
        build(Config, {section: {key: value}})


def test_command_timeout_cross_check_uses_the_free_running_period():
    cfg = build(Config, {"emulator": {"command_timeout_s": 0.004}})  # 4 periods of 1 ms: fine
    assert cfg.emulator.command_timeout_s == 0.004
    with pytest.raises(ConfigError, match="emulator.command_timeout_s"):
        build(Config, {"emulator": {"command_timeout_s": 0.004, "mode": "free", "free_period_s": 0.002}})
    assert dataclasses.is_dataclass(cfg)

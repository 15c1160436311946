"""Issue 9 item 4: freshness that survives stalls.

A receipt stamp says when a frame reached the controller, not when it was
sampled: after a stall a queue of old samples arrives with fresh stamps and
in-order counters.  The checker judges the stream's timing too (silence,
bursts, settling; drivers/e2e.py), the node uses the newest sample only and
does not step the controller on a backlog; it tells the controller about the
gap when live data returns.
"""
from __future__ import annotations

import pytest

from drivers.e2e import E2EChecker, E2EConfig
from runtime.frames import load_frames
from faultinject import ARM_AFTER, Fault, State, armed_rig, cycles_until, sensor_frames_held

MS = 1_000_000


@pytest.fixture(scope="module")
def pos():
    return load_frames()["position"]


def checker(pos, **cfg):
    return E2EChecker.for_codec(pos, E2EConfig(**cfg), period_s=1e-3)


def feed(chk, pos, stamps, first=0):
    """Frames with in-order counters at the given receipt stamps; returns ``live`` after each."""
    out = []
    for i, t in enumerate(stamps):
        assert chk.check(pos.encode((0.0, 0.0), first + i), t) <= 2
        out.append(chk.live)
    return out


def test_a_live_stream_is_live(pos):
    chk = checker(pos)
    assert all(feed(chk, pos, [k * MS for k in range(50)]))
    assert chk.stalls == chk.bursts == 0


def test_jitter_and_a_late_frame_followed_by_an_on_time_one_stay_live(pos):
    chk = checker(pos)
    stamps = [k * MS + (600_000 if k % 2 else 100_000) for k in range(20)]  # 0.1 / 0.6 period
    stamps += [20 * MS + 10_000, 20 * MS + 150_000, 21 * MS + 400_000]      # late, on time 0.14 P after it
    assert all(feed(chk, pos, stamps))


def test_a_burst_after_a_stall_is_not_live_until_it_settles(pos):
    chk = checker(pos)
    live = feed(chk, pos, [k * MS for k in range(10)])
    t0 = 110 * MS  # 100 periods of silence, then 100 queued samples 20 us apart
    live += feed(chk, pos, [t0 + i * 20_000 for i in range(100)], first=10)
    t1 = t0 + 100 * 20_000
    live += feed(chk, pos, [t1 + k * MS for k in range(1, 6)], first=110)  # live again, one a period
    assert all(live[:10])
    assert not any(live[10:110]), "a backlog sample counted as live"
    assert chk.stalls == 1 and chk.bursts >= 98
    assert live[110:] == [False, True, True, True, True]  # settle_periods = 2


def test_stale_periods_sets_the_silence(pos):
    """e2e.stale_periods acts: a 7-period silence is a stall at 5 periods, not at 10."""
    for stale, expect in ((5.0, False), (10.0, True)):
        chk = checker(pos, stale_periods=stale)
        live = feed(chk, pos, [0, MS, 2 * MS, 9 * MS], first=0)
        assert live[-1] is expect


def test_burst_frames_and_fraction_are_the_burst_rule(pos):
    stamps = [0, MS, 2 * MS, 2 * MS + 10_000, 2 * MS + 20_000]
    assert feed(checker(pos), pos, stamps)[-2:] == [True, False]
    assert feed(checker(pos, burst_frames=1), pos, stamps)[-2:] == [False, False]
    assert feed(checker(pos, burst_fraction=0.0), pos, stamps)[-2:] == [True, True]


def test_e2e_freshness_keys_are_checked():
    from runtime.config import Config
    from runtime.config.schema import build
    from runtime.errors import ConfigError

    for key, value in (("burst_fraction", 1.0), ("burst_frames", 0), ("settle_periods", -1.0)):
        with pytest.raises(ConfigError, match=f"e2e.{key}"):
            build(Config, {"e2e": {key: value}})
    with pytest.raises(ConfigError, match="e2e.stale_periods"):
        build(Config, {"e2e": {"stale_periods": 2.0, "max_delta": 3}})


# --- the node, in lockstep -------------------------------------------------------------------


def spy_steps(rig):
    """Record the (position, velocity) each controller step used, and every notice_gap."""
    steps, gaps = [], []
    ctrl = rig.node.control
    real_step, real_gap = ctrl.step, ctrl.notice_gap

    def step(t, y, v, p1, p2):
        steps.append((y, v))
        return real_step(t, y, v, p1, p2)

    def notice_gap(n):
        gaps.append(n)
        real_gap(n)

    ctrl.step, ctrl.notice_gap = step, notice_gap
    return steps, gaps


def test_a_gateway_backlog_is_not_stepped_on(rig_cfg):
    """The emulator's sensor frames are held back 100 cycles (a stalled sender or gateway), then
    released at once: none of the queued samples drives the controller; it sees one gap."""
    n_stall = 100
    with armed_rig(rig_cfg, supervisor={"sensor_timeout_s": 0.5}) as rig:
        pos_codec = rig.node.sensors.pos_codec
        with sensor_frames_held(rig) as held:
            for _ in range(n_stall):
                rig.step()
        stale = {tuple(pos_codec.decode(d)) for cid, d in held if cid == pos_codec.can_id}
        assert len(stale) == n_stall
        steps, gaps = spy_steps(rig)
        for cid, d in held:
            rig.emu_link.send(cid, d)
        for _ in range(30):
            rig.step()
        assert rig.supervisor.armed  # a held command, not a fault: the timeout is 0.5 s
        used_stale = [s for s in steps if s in stale]
        assert not used_stale, f"{len(used_stale)} backlog samples stepped on"
        assert len(steps) >= 20  # and live control resumed
        assert gaps and gaps[0] >= n_stall
        assert rig.node.backlog_cycles >= 1


def test_a_stalled_emulator_does_not_feed_its_backlog(rig_cfg):
    """The issue's scenario in lockstep: the emulator stops for 100 cycles (SYNCs queue up for it),
    then handles them all; the controller steps on no sample that answered an old SYNC."""
    n_stall = 100
    with armed_rig(rig_cfg, supervisor={"sensor_timeout_s": 0.5}) as rig:
        em = rig.emulator
        answers = []  # (SYNC period counter answered, cycle it was handled in, published (y, v))
        pos_codec = rig.node.sensors.pos_codec
        # The emulator sends its position frames through the sender it looked up once
        # (Transmitter.sender), not through tx.send: spy on that.
        real_send = em._send_position

        def send_position(values):
            answers.append((em.last_sync_counter, rig.k & 0xFF, tuple(pos_codec.decode(
                pos_codec.encode(values, 0)))))
            return real_send(values)

        em._send_position = send_position
        peers = rig.waiter.peers
        rig.waiter.peers = []
        real_poll = em.poll
        em.poll = lambda: 0  # the emulator process is stopped
        for _ in range(n_stall):
            rig.step()
        em.poll = real_poll
        rig.waiter.peers = peers
        steps, gaps = spy_steps(rig)
        for _ in range(40):
            rig.step()
        stale = {yv for counter, k, yv in answers if counter != k}
        assert stale, "no sample answered an old SYNC: the check below would test nothing"
        used = [s for s in steps if s in stale]
        assert not used, f"{len(used)} samples answering old SYNCs were stepped on"
        assert len(steps) >= 30 and rig.supervisor.armed
        assert gaps and gaps[0] >= n_stall


def test_rearm_resets_the_checkers(rig_cfg):
    """A reset re-arms the E2E checkers, as drivers/e2e.py says: with resync off, a sender whose
    counter jumped is locked out until its counter wraps round to the frozen one (up to 15
    frames) -- or until a reset, after which its next frame is accepted (OK_SYNC)."""
    with armed_rig(rig_cfg, e2e={"resync_frames": 0}) as rig:
        rig.emulator.tx.counters["position"] += 7  # the sensor node restarted, say: 8 ahead
        n = cycles_until(rig, lambda: rig.supervisor.state == State.FAULT, 10)
        assert n is not None and rig.supervisor.fault == Fault.E2E_ERROR_STREAK
        rig.supervisor.request_reset()
        m = cycles_until(rig, lambda: rig.supervisor.armed, 3 * ARM_AFTER)
        assert m is not None
        assert m <= ARM_AFTER + 2  # the wrap alone would take 8 - n more frames first
        assert rig.node.rearms == 1 and rig.node.sensors.pos_check.resyncs == 0

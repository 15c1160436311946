"""Pacer, histogram, stats and housekeeping logic, all on an injected clock.

No test here asserts a wall-clock duration: the VM stalls for milliseconds at
random.  Threads are only waited for with generous timeouts.
"""
from __future__ import annotations

import json
import math
import random
import threading

import pytest

from runtime.config.schema import ConfigError, build, validate_defaults
from runtime.rt.histogram import _N_BUCKETS, DISPLAY_EDGES_NS, Histogram, _bucket_bounds, _bucket_index
from runtime.rt.housekeeping import Housekeeping, Throttle, loop_warnings
from runtime.rt.pacer import (
    FAULT_OVERRUN_STREAK,
    FAULT_STALL,
    FakeClock,
    LoopConfig,
    LoopStats,
    MonotonicClock,
    Pacer,
    fault_names,
)

P = 1_000_000  # 1 ms
M = 200_000  # spin margin


def make(period=P, margin=M, **kw):
    clock = FakeClock(start_ns=10 * P)
    return clock, Pacer(period, margin, clock, **kw)


def cycle(pacer, clock, compute_ns=100_000):
    late = pacer.wait()
    clock.advance(compute_ns)
    pacer.end_cycle()
    return late


# --------------------------------------------------------------------------- config
class TestLoopConfig:
    def test_defaults_are_in_range(self):
        validate_defaults(LoopConfig)
        cfg = LoopConfig()
        assert cfg.period_ns == 1_000_000 and cfg.spin_margin_ns == 200_000
        assert cfg.rt_priority == 80 and cfg.cpu_affinity == () and cfg.lock_memory and cfg.freeze_gc

    def test_build_from_mapping(self):
        cfg = build(LoopConfig, {"period_s": "5e-4", "cpu_affinity": [1, 3], "rt_priority": 0}, "loop")
        assert cfg.period_ns == 500_000 and cfg.cpu_affinity == (1, 3) and cfg.rt_priority == 0

    @pytest.mark.parametrize(
        "data, key",
        [
            ({"period_s": 1e-6}, "loop.period_s"),
            ({"rt_priority": 100}, "loop.rt_priority"),
            ({"spin_margin_s": 0.02}, "loop.spin_margin_s"),
            ({"period_s": 1e-4, "spin_margin_s": 2e-4}, "loop.spin_margin_s"),
            ({"cpu_affinity": [-1]}, "loop.cpu_affinity[0]"),
            ({"cpu_affinity": [1, 1]}, "loop.cpu_affinity"),
            ({"period_s": 0.5, "stall_fault_s": 0.5}, "loop.stall_fault_s"),
        ],
    )
    def test_refused_with_key_path(self, data, key):
        with pytest.raises(ConfigError) as ei:
            build(LoopConfig, data, "loop")
        assert ei.value.key_path == key

    def test_unknown_key_did_you_mean(self):
        with pytest.raises(ConfigError, match="did you mean 'rt_priority'"):
            build(LoopConfig, {"rt_priorty": 10}, "loop")

    def test_pacer_from_config(self):
        cfg = LoopConfig(period_s=5e-4, spin_margin_s=1e-4, overrun_fault_streak=3, stall_fault_s=0.1)
        p = Pacer.from_config(cfg, FakeClock())
        assert (p.period_ns, p.spin_margin_ns, p.overrun_fault_streak, p.stall_fault_ns) == (
            500_000, 100_000, 3, 100_000_000)

    def test_pacer_rejects_bad_arguments(self):
        with pytest.raises(ValueError):
            Pacer(0)
        with pytest.raises(ValueError):
            Pacer(P, P)


# --------------------------------------------------------------------------- histogram
class TestHistogram:
    def test_buckets_are_contiguous_and_contain_their_values(self):
        for i in range(_N_BUCKETS - 1):
            assert _bucket_bounds(i)[1] == _bucket_bounds(i + 1)[0]
        rng = random.Random(1)
        for v in list(range(0, 3000)) + [rng.randrange(1, 2**31) for _ in range(20000)]:
            lo, hi = _bucket_bounds(_bucket_index(v))
            assert lo <= v < hi
            assert (hi - lo) <= max(1, v / 64)  # <= 1/64 relative width

    def test_small_values_exact_and_stats(self):
        h = Histogram()
        for v in (5, 5, 7, 100):
            h.record(v)
        assert h.count == 4 and h.max == 100 and h.snapshot().min_ns == 5
        assert h.percentile(50) == 5 and h.percentile(75) == 7 and h.percentile(100) == 100

    def test_percentiles_conservative_within_resolution(self):
        h = Histogram()
        values = [v * 1000 for v in range(1, 10001)]  # 1 µs .. 10 ms
        for v in values:
            h.record(v)
        for p in (50, 90, 99, 99.9):
            exact = values[math.ceil(p / 100 * len(values)) - 1]
            got = h.percentile(p)
            assert exact <= got <= exact * (1 + 1 / 64) + 1
        assert h.percentile(100) == h.max == 10_000_000

    def test_negative_clamped_and_overflow(self):
        h = Histogram()
        h.record(-5)
        h.record(10**13)  # ~3 hours
        s = h.snapshot()
        assert s.counts[0] == 1 and s.counts[-1] == 1
        assert h.max == 10**13 and h.percentile(100) == 10**13

    def test_empty(self):
        h = Histogram()
        s = h.snapshot()
        assert h.percentile(99) is None and s.mean_ns is None
        assert s.stats_us() == {"count": 0, "p50": None, "p99": None, "p99_9": None, "max": None, "mean": None}

    def test_snapshot_is_a_copy_and_reset(self):
        h = Histogram()
        h.record(1000)
        s = h.snapshot()
        h.record(2000)
        assert s.count == 1 and sum(s.counts) == 1
        h.reset()
        assert h.count == 0 and h.max == 0 and sum(h.snapshot().counts) == 0

    def test_window_minus(self):
        h = Histogram()
        for _ in range(10):
            h.record(1000)
        old = h.snapshot()
        h.record(50_000)
        w = h.snapshot().minus(old)
        assert w.count == 1 and sum(w.counts) == 1 and 49_000 <= w.max_ns <= 50_000
        assert w.percentile(50) == w.max_ns

    def test_display_bins_cover_all(self):
        h = Histogram()
        for v in (0, 999, 1000, 1500, 2_000_000, 3 * 10**9):
            h.record(v)
        bins = h.snapshot().bins()
        assert len(bins) == len(DISPLAY_EDGES_NS) + 1 and sum(bins) == 6
        assert bins[0] == 2 and bins[1] == 2 and bins[-1] == 1


# --------------------------------------------------------------------------- pacer
class TestPacing:
    def test_absolute_deadlines_do_not_drift(self):
        clock, p = make()
        rng = random.Random(2)
        p.start()
        t0 = clock.now_ns()
        for k in range(1, 1001):
            late = p.wait()
            assert late == 0 and p.deadline_ns == t0 + k * P and clock.now_ns() == p.deadline_ns
            clock.advance(rng.randrange(0, 700_000))  # variable compute never shifts the grid
            p.end_cycle()
        st = p.stats
        assert st.cycles == p.cycle == 1000 and st.missed_own == st.missed_stall == 0
        assert clock.sleeps == 1000  # slept every cycle, never sleep(period)

    def test_sleeps_until_deadline_minus_margin_then_spins(self):
        clock, p = make()
        targets = []
        clock.on_sleep = lambda c, t: targets.append(t)
        p.start()
        for _ in range(3):
            cycle(p, clock)
        assert [t + M for t in targets] == [p.deadline_ns - 2 * P, p.deadline_ns - P, p.deadline_ns]
        # the 200 µs spin per cycle is on-CPU time
        assert p.stats.cpu_ns == 3 * (M + 100_000) - 100_000

    def test_no_sleep_when_margin_not_available(self):
        clock, p = make()
        p.start()
        p.wait()
        clock.advance(P - 100_000)  # within the margin of the next deadline
        p.end_cycle()
        sleeps = clock.sleeps
        assert p.wait() == 0 and clock.sleeps == sleeps

    def test_timer_overshoot_absorbed_by_spin_margin(self):
        clock = FakeClock(sleep_overshoot_ns=150_000)
        p = Pacer(P, M, clock)
        assert [cycle(p, clock) for _ in range(5)] == [0] * 5
        clock.sleep_overshoot_ns = 250_000  # beyond the margin: 50 µs late
        assert cycle(p, clock) == 50_000
        assert p.stats.sched_latency.max == 50_000 and p.stats.missed_stall == 0

    def test_start_is_implicit_and_first_period_is_one_period(self):
        clock, p = make()
        t0 = clock.now_ns()
        assert p.wait() == 0 and p.deadline_ns == t0 + P and p.dt_ns == P and p.cycle == 1

    def test_end_cycle_is_implied_by_wait(self):
        clock, p = make()
        p.wait()
        clock.advance(300_000)
        p.wait()  # no end_cycle: compute measured up to this call
        assert p.stats.compute.count == 1 and p.stats.compute.max == 300_000
        assert p.end_cycle() >= 0 and p.end_cycle() == 0  # second call is a no-op


class TestOverrunPolicy:
    def test_stall_in_sleep_skips_ahead_without_burst(self):
        clock, p = make()
        p.start()
        t0 = clock.now_ns()
        for _ in range(3):
            cycle(p, clock)
        clock.stall_next_sleep(5_300_000)  # sleep returns 5.3 ms late (wake at D + 5.1 ms)
        late = p.wait()
        assert late == 5_100_000
        assert p.missed == 5 and p.deadline_ns == t0 + 9 * P  # serving the slot of D + 5 P
        assert p.next_deadline_ns == t0 + 10 * P > clock.now_ns()
        clock.advance(100_000)
        p.end_cycle()
        sleeps = clock.sleeps
        assert p.wait() == 0 and clock.sleeps == sleeps + 1  # slept: no catch-up burst
        st = p.stats
        assert (st.missed_stall, st.stall_events, st.missed_own) == (5, 1, 0)
        assert st.longest_stall_ns == 5_100_000
        assert st.sched_latency.max == 0  # the stall wake is excluded from scheduling latency
        assert st.wake_latency.max == 5_100_000
        assert st.period_jitter_clean.max == 100_000  # the cycle after the stall is 100 µs short

    @pytest.mark.parametrize("late", [P, P + 1, 2 * P - 1, 2 * P, 7 * P + 123, 40 * P])
    def test_next_deadline_is_first_grid_point_after_wake(self, late):
        clock, p = make()
        p.start()
        cycle(p, clock)
        d = p.next_deadline_ns
        clock.stall_next_sleep(late + M)
        assert p.wait() == late
        # ros2_control: next' = d + P; if next' < now: next' += ceil((now - next')/P) * P
        now, nxt = clock.now_ns(), d + P
        if nxt < now:
            nxt += math.ceil((now - nxt) / P) * P
        expected_next = nxt if nxt > now else nxt + P  # equal: ros2 runs it now (the slot we serve)
        assert p.next_deadline_ns == expected_next
        assert (p.next_deadline_ns - d) % P == 0 and now < p.next_deadline_ns <= now + P
        assert p.missed == late // P

    def test_late_but_less_than_a_period_is_not_a_miss(self):
        clock, p = make()
        p.wait()
        clock.advance(P + 400_000)  # own overrun: arrives 400 µs late
        p.end_cycle()
        assert p.wait() == 400_000 and p.missed == 0
        st = p.stats
        assert st.missed_own == st.missed_stall == 0 and st.overruns_own == 1
        assert st.sched_latency.count == 1  # the late arrival did not sleep: not a scheduling sample
        assert st.wake_latency.count == 2

    def test_own_overrun_attribution(self):
        clock, p = make()
        cycle(p, clock)
        p.wait()
        clock.advance(3_500_000)  # on-CPU compute of 3.5 periods
        p.end_cycle()
        late = p.wait()
        st = p.stats
        assert late == 2_500_000 and p.missed == 2
        assert (st.missed_own, st.missed_stall, st.stall_events) == (2, 0, 0)
        assert st.overruns_own == 1 and st.own_overrun_streak == 1 and st.longest_stall_ns == 0

    def test_stall_during_compute_is_a_machine_stall(self):
        clock, p = make()
        cycle(p, clock)
        p.wait()
        clock.advance(200_000)
        clock.stall(3_300_000)  # off-CPU for 3.3 periods inside the compute
        p.end_cycle()
        p.wait()
        st = p.stats
        assert (st.missed_own, st.missed_stall, st.stall_events) == (0, 2, 1)
        assert st.overruns_own == 0 and st.overruns_stall == 1 and st.own_overrun_streak == 0

    def test_short_block_in_compute_still_counts_as_own(self):
        clock, p = make()
        p.wait()
        clock.advance(900_000)
        clock.block(500_000)  # blocked less than a period: the loop's own doing
        p.end_cycle()
        assert p.stats.overruns_own == 1

    def test_stall_between_end_cycle_and_wait(self):
        clock, p = make()
        p.wait()
        clock.advance(100_000)
        p.end_cycle()
        clock.stall(3_000_000)  # arrives 2.1 ms after the next deadline
        p.wait()
        assert (p.stats.missed_stall, p.stats.missed_own) == (2, 0)


class TestFaults:
    def test_overrun_streak_fault_latches(self):
        clock, p = make(overrun_fault_streak=5)
        for _ in range(4):
            cycle(p, clock, compute_ns=1_200_000)
        assert p.fault == 0 and p.stats.own_overrun_streak == 4
        cycle(p, clock, compute_ns=100_000)  # a good cycle resets the streak
        assert p.stats.own_overrun_streak == 0 and p.stats.max_own_overrun_streak == 4
        for _ in range(5):
            cycle(p, clock, compute_ns=1_200_000)
        assert p.fault == FAULT_OVERRUN_STREAK and not p.healthy
        assert p.clear_fault() is False  # streak still there: no reset edge
        cycle(p, clock)
        assert p.fault == FAULT_OVERRUN_STREAK  # latched
        assert p.clear_fault() is True and p.fault == 0 and p.stats.faults == 0

    def test_stalled_overrun_does_not_advance_the_streak(self):
        clock, p = make(overrun_fault_streak=2)
        cycle(p, clock, compute_ns=1_200_000)
        p.wait()
        clock.stall(2_000_000)
        p.end_cycle()
        assert p.stats.own_overrun_streak == 1 and p.fault == 0

    def test_single_long_gap_is_a_stall_fault(self):
        clock, p = make(stall_fault_ns=50 * P)
        cycle(p, clock)
        clock.stall_next_sleep(40 * P)
        cycle(p, clock)
        cycle(p, clock)  # (a cycle that sleeps, so that the next stall hits a sleep)
        assert p.fault == 0
        clock.stall_next_sleep(60 * P)
        cycle(p, clock)
        assert p.fault == FAULT_STALL and fault_names(p.fault) == ["stall"]
        assert p.stats.summary()["faults"] == ["stall"]

    def test_long_own_compute_is_also_a_stall_fault(self):
        clock, p = make(stall_fault_ns=50 * P)
        p.wait()
        clock.advance(80 * P)  # the valve was unattended for 80 ms, whatever the cause
        p.end_cycle()
        p.wait()
        assert p.fault & FAULT_STALL and p.stats.missed_own == 79


# --------------------------------------------------------------------------- stats
SUMMARY_KEYS = {
    "schema", "period_us", "cycles", "elapsed_s", "cpu_pct", "missed_own", "missed_stall", "missed_total",
    "stall_events", "longest_stall_us", "max_gap_us", "overruns_own", "overruns_stall", "own_overrun_streak",
    "max_own_overrun_streak", "period_error_min_us", "period_error_max_us", "faults",
    "wake_latency_us", "sched_latency_us", "period_jitter_us", "period_jitter_clean_us", "compute_us",
}


class TestLoopStats:
    def test_summary_keys_are_stable_and_json(self):
        clock, p = make()
        for _ in range(100):
            cycle(p, clock)
        s = p.stats.summary()
        assert set(s) == SUMMARY_KEYS
        assert set(s["compute_us"]) == {"count", "p50", "p99", "p99_9", "max", "mean"}
        assert s["compute_us"]["p50"] == 100.0 and s["cycles"] == 100 and s["elapsed_s"] == 0.1
        assert s["cpu_pct"] == pytest.approx(100 * (100 * 300_000 - 100_000) / (100 * P), abs=0.01)
        json.dumps(s)
        b = p.stats.summary(bins=True)
        assert set(b) == SUMMARY_KEYS | {"bins"}
        assert sum(b["bins"]["wake_latency"]) == 100 and len(b["bins"]["edges_us"]) == len(DISPLAY_EDGES_NS)

    def test_signed_period_error(self):
        clock, p = make()
        cycle(p, clock)
        clock.sleep_overshoot_ns = M + 300_000  # next wake 300 µs late, the one after 300 µs early
        cycle(p, clock)
        clock.sleep_overshoot_ns = 0
        cycle(p, clock)
        s = p.stats.summary()
        assert s["period_error_max_us"] == 300.0 and s["period_error_min_us"] == -300.0
        assert s["period_jitter_us"]["max"] == 300.0

    def test_reset(self):
        clock, p = make()
        for _ in range(10):
            cycle(p, clock)
        p.stats.reset()
        s = p.stats.summary()
        assert s["cycles"] == 0 and s["compute_us"]["count"] == 0

    def test_standalone_stats_object(self):
        st = LoopStats(P)
        clock = FakeClock()
        p = Pacer(P, M, clock, st)
        cycle(p, clock)
        assert p.stats is st and st.cycles == 1


class TestMonotonicClock:
    def test_smoke(self):
        c = MonotonicClock()
        t = c.now_ns()
        c.sleep_until_ns(t - 1)  # in the past: returns at once
        assert c.spin_until_ns(t + 1000) >= t + 1000
        assert c.cpu_ns() >= 0


# --------------------------------------------------------------------------- housekeeping
class TestHousekeeping:
    def test_calls_back_off_the_calling_thread_and_stops(self):
        got = []
        ticked = threading.Event()
        main = threading.get_ident()

        def cb(summary):
            got.append((summary, threading.get_ident()))
            if len(got) >= 3:
                ticked.set()

        clock, p = make()
        cycle(p, clock)
        hk = Housekeeping(p.stats.summary, cb, interval_s=0.005)
        with hk:
            assert ticked.wait(10.0)
        assert not hk.alive
        hk.check()
        assert got[0][0]["cycles"] == 1 and all(ident != main for _, ident in got)

    def test_exception_is_stored_and_reraised(self):
        def cb(summary):
            raise RuntimeError("publish failed")

        hk = Housekeeping(lambda: {}, cb, interval_s=0.001).start()
        hk._thread.join(10.0)
        assert not hk.alive  # stops: the watchdog will no longer be fed
        with pytest.raises(RuntimeError, match="publish failed"):
            hk.check()
        hk.stop()

    def test_demotes_inherited_realtime(self, monkeypatch):
        import os

        calls = []
        monkeypatch.setattr(os, "sched_getscheduler", lambda pid: os.SCHED_FIFO)
        monkeypatch.setattr(os, "sched_setscheduler", lambda pid, pol, prm: calls.append(pol))
        hk = Housekeeping(lambda: {}, lambda s: None, interval_s=60)
        hk.start()
        hk.stop()
        assert hk.demoted is True and calls == [os.SCHED_OTHER]

    def test_bad_interval(self):
        with pytest.raises(ValueError):
            Housekeeping(dict, print, interval_s=0)


def test_throttle():
    t = [0.0]
    th = Throttle(1.0, now=lambda: t[0])
    assert th.allow("a") and not th.allow("a") and th.allow("b")
    t[0] = 0.99
    assert not th.allow("a")
    t[0] = 1.0
    assert th.allow("a") and th.suppressed == {"a": 2}


def test_loop_warnings():
    clock, p = make()
    cycle(p, clock)
    s0 = p.stats.summary()
    assert loop_warnings(None, s0) == []
    clock.stall_next_sleep(3 * P)
    cycle(p, clock)
    cycle(p, clock, compute_ns=2_500_000)
    cycle(p, clock)
    keys = [k for k, _ in loop_warnings(s0, p.stats.summary())]
    assert keys == ["missed_own", "missed_stall"]

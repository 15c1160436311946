"""Fixed-rate pacing of the control loop and its timing statistics.

Pure logic with an injected clock: the same :class:`Pacer` runs the real
daemon (:class:`MonotonicClock`) and lockstep tests (:class:`FakeClock`).

Real-time contract
------------------
Methods marked **loop path** (``Pacer.wait``, ``Pacer.end_cycle``,
``Histogram.record``) must stay real-time safe: no logging, no I/O, no locks,
no allocation beyond Python ints/floats, and no blocking other than the one
intended sleep.  Everything else (``LoopStats.summary``, snapshots,
:class:`Housekeeping`) runs on the housekeeping thread, never inside the loop.
A :class:`Pacer` belongs to one thread: its CPU clock is that thread's.

Pacing
------
Deadlines are absolute, ``next += period`` (never ``sleep(period)``, which
would accumulate the wake-up latency and the compute time into drift).
``wait()`` sleeps until ``deadline - spin_margin`` with the OS sleep
(``time.sleep`` is ``clock_nanosleep`` grade in CPython 3.11) and then spins on
the clock until the deadline: the sleep absorbs the bulk of the period without
burning CPU, the spin removes the timer slack/wake-up latency from the last
``spin_margin`` (measured here: p99 lateness < 10 µs under SCHED_FIFO).  A pure
busy-wait is not used because SCHED_FIFO busy loops are throttled by the RT
bandwidth limit (``sched_rt_runtime_us``).

Overrun policy (after ros2_control ``sleeping_policies.cpp``)
-------------------------------------------------------------
Let ``D`` be the deadline ``wait()`` is waiting for and ``W`` the wake time,
``late = W - D``.  When ``late < period`` the cycle simply runs late (its
lateness goes into the histogram; the next deadline is still ``D + period``).
When ``late >= period``, one or more later deadlines have already passed too:
``missed = late // period`` deadlines are *skipped* (counted, never run), the
cycle runs now for the slot ``D + missed*period`` and the next deadline is
``D + (missed+1)*period`` — the loop never tries to catch up with a burst of
back-to-back cycles.  (ros2_control computes ``ceil((now-next)/period)`` on the
deadline *after* ``next += period``; that is the same count.)

Attribution of misses — the rule
--------------------------------
Every skipped deadline is attributed either to the loop's **own overrun** or to
a **machine stall** (the process was not scheduled):

1. At ``end_cycle()`` the cycle's compute time ``C = end - wake`` (wall) and
   its thread CPU time ``C_cpu`` are measured.  The cycle is an *own overrun*
   when ``C > period`` **and** ``C - C_cpu < period``: it took longer than its
   budget while being on the CPU for all but less than one period of it.  If it
   was off the CPU for a whole period or more inside the compute, the machine
   took the CPU away (host stall, preemption) and the cycle is counted as
   ``overruns_stall`` instead.  Blocking on purpose (e.g. a CAN receive with a
   timeout) is off-CPU time too, so the compute must not block for a whole
   period — the tie-breaker would blame the machine.
2. At the next wake, when deadlines were missed: if the previous cycle was an
   own overrun, the misses are ``missed_own``; otherwise they are
   ``missed_stall`` (one ``stall_events``): either the sleep returned at least
   a period late, or the time went between ``end_cycle()`` and ``wait()``, or
   the compute was stalled off-CPU as in 1.
3. Limitation: a hypervisor may charge a host stall to the thread's CPU
   time (no or partial steal-time accounting); a stall during compute then
   looks like an own overrun.  Observed on the 2-core development VM: about
   one cycle in 10^4 at 2 kHz with no work at all (compute 2.65 ms, thread CPU
   2.67 ms).  The streak fault (below) needs several *consecutive* own
   overruns, so such isolated misattributions do not fault.

``own_overrun_streak`` counts consecutive own overruns (a cycle with
``C <= period`` resets it; a stalled cycle leaves it unchanged).

Faults (latched, like LinuxCNC ``estop_latch``; cleared by ``clear_fault()``):

* ``overrun_streak``: ``own_overrun_streak >= overrun_fault_streak``.
* ``stall``: one gap between consecutive cycle starts longer than
  ``stall_fault_s`` — the valve was unattended that long, whatever the cause
  (attribution only decides which counter grows).

Statistics
----------
Histograms (:class:`Histogram`, HdrHistogram-like log-linear, ~1.6 % relative
resolution, 1 ns to 2.1 s plus overflow):

* ``wake_latency``: ``W - D`` for every cycle (full lateness of the deadline).
* ``sched_latency``: the same, only for cycles that actually slept (``wait()``
  was entered before its deadline) and were not a machine-stall miss.  This is
  the machine's scheduling latency, what LinuxCNC's latency-test measures, and
  what the latency-test verdict uses.
* ``period_jitter``: ``|actual period - nominal|`` (absolute, like LinuxCNC
  ``timedelta.jitter``; the signed extremes are kept as ``period_error_*``),
  ``period_jitter_clean`` without machine-stall cycles.
* ``compute``: ``end_cycle() - wake``.

Torn reads: the housekeeping thread reads histograms and counters while the
loop writes them, without a lock.  A summary may therefore mix values from two
consecutive cycles (e.g. a count one sample ahead of the buckets); that is
accepted for 1 Hz monitoring.  ``reset()`` from another thread may lose or keep
a sample being recorded at that moment.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Protocol

from runtime.config.sections import LoopConfig
from runtime.rt.histogram import DISPLAY_EDGES_NS, NS_PER_S, Histogram

__all__ = [
    "LoopConfig",
    "Clock",
    "MonotonicClock",
    "FakeClock",
    "Pacer",
    "LoopStats",
    "FAULT_OVERRUN_STREAK",
    "FAULT_STALL",
    "fault_names",
    "SUMMARY_SCHEMA",
]



# --------------------------------------------------------------------------- config
# --------------------------------------------------------------------------- clocks
class Clock(Protocol):
    """What the pacer needs from time.  All values are integer nanoseconds.

    ``now_ns``: a monotonic clock (CLOCK_MONOTONIC for the real one).
    ``cpu_ns``: CPU time consumed by the calling thread (the stall tie-breaker).
    ``sleep_until_ns``: block until about ``t_ns`` (may return late, never
    needs to be exact).  ``spin_until_ns``: busy-wait until ``now >= t_ns`` and
    return that ``now``.
    """

    def now_ns(self) -> int: ...

    def cpu_ns(self) -> int: ...

    def sleep_until_ns(self, t_ns: int) -> None: ...

    def spin_until_ns(self, t_ns: int) -> int: ...


class MonotonicClock:
    """The real clock: ``time.monotonic_ns`` (CLOCK_MONOTONIC), ``time.sleep``."""

    __slots__ = ()

    now_ns = staticmethod(time.monotonic_ns)
    cpu_ns = staticmethod(time.thread_time_ns)

    @staticmethod
    def sleep_until_ns(t_ns: int, _mono=time.monotonic_ns, _sleep=time.sleep) -> None:
        """Loop path: sleep the remaining time (one float, no other allocation)."""
        remaining = t_ns - _mono()
        if remaining > 0:
            _sleep(remaining * 1e-9)

    @staticmethod
    def spin_until_ns(t_ns: int, _mono=time.monotonic_ns) -> int:
        """Loop path: busy-wait on the clock until ``t_ns``; returns the time read."""
        now = _mono()
        while now < t_ns:
            now = _mono()
        return now


class FakeClock:
    """A deterministic clock for tests and lockstep runs: sleeping is instant.

    * ``advance(ns)``: the thread computes for ``ns`` (wall and CPU time).
    * ``block(ns)`` / ``stall(ns)``: ``ns`` pass with the thread off the CPU
      (a blocking call or a machine stall — indistinguishable on purpose).
    * ``stall_next_sleep(ns)``: the next sleep returns ``ns`` late.
    * ``sleep_overshoot_ns``: every sleep returns this late (timer slack).
    * ``on_sleep``: optional hook ``f(clock, target_ns)`` called before each
      sleep completes (lockstep: step the emulator up to ``target_ns``).
    """

    def __init__(self, start_ns: int = 0, *, sleep_overshoot_ns: int = 0):
        self.t = int(start_ns)
        self.cpu = 0
        self.sleep_overshoot_ns = int(sleep_overshoot_ns)
        self.sleeps = 0
        self.on_sleep: Callable[[FakeClock, int], None] | None = None
        self._pending_sleep_stall = 0

    def now_ns(self) -> int:
        return self.t

    def cpu_ns(self) -> int:
        return self.cpu

    def sleep_until_ns(self, t_ns: int) -> None:
        self.sleeps += 1
        if self.on_sleep is not None:
            self.on_sleep(self, t_ns)
        if t_ns > self.t:
            self.t = t_ns
        self.t += self.sleep_overshoot_ns + self._pending_sleep_stall
        self._pending_sleep_stall = 0

    def spin_until_ns(self, t_ns: int) -> int:
        if t_ns > self.t:
            self.cpu += t_ns - self.t
            self.t = t_ns
        return self.t

    def advance(self, ns: int) -> None:
        self.t += int(ns)
        self.cpu += int(ns)

    def block(self, ns: int) -> None:
        self.t += int(ns)

    stall = block

    def stall_next_sleep(self, ns: int) -> None:
        self._pending_sleep_stall += int(ns)


# --------------------------------------------------------------------------- stats
FAULT_OVERRUN_STREAK = 1
FAULT_STALL = 2
_FAULT_NAMES = ((FAULT_OVERRUN_STREAK, "overrun_streak"), (FAULT_STALL, "stall"))

#: ``schema`` value of :meth:`LoopStats.summary`; bump when a key changes meaning.
SUMMARY_SCHEMA = "arcnn-hil.loop-stats/1"


def fault_names(mask: int) -> list[str]:
    return [name for bit, name in _FAULT_NAMES if mask & bit]


class LoopStats:
    """Counters and histograms of one loop, written in place by the pacer."""

    __slots__ = (
        "period_ns", "start_ns", "start_cpu_ns", "last_wake_ns", "cpu_ns",
        "cycles", "missed_own", "missed_stall", "stall_events", "overruns_own",
        "overruns_stall", "own_overrun_streak", "max_own_overrun_streak",
        "longest_stall_ns", "max_gap_ns", "period_error_min_ns", "period_error_max_ns",
        "faults",
        "wake_latency", "sched_latency", "period_jitter", "period_jitter_clean", "compute",
    )

    def __init__(self, period_ns: int):
        self.period_ns = int(period_ns)
        self.wake_latency = Histogram()
        self.sched_latency = Histogram()
        self.period_jitter = Histogram()
        self.period_jitter_clean = Histogram()
        self.compute = Histogram()
        self._zero_counters()

    def _zero_counters(self) -> None:
        self.start_ns = 0
        self.start_cpu_ns = 0
        self.last_wake_ns = 0
        self.cpu_ns = 0
        self.cycles = 0
        self.missed_own = 0
        self.missed_stall = 0
        self.stall_events = 0
        self.overruns_own = 0
        self.overruns_stall = 0
        self.own_overrun_streak = 0
        self.max_own_overrun_streak = 0
        self.longest_stall_ns = 0
        self.max_gap_ns = 0
        self.period_error_min_ns = 0
        self.period_error_max_ns = 0
        self.faults = 0

    def reset(self) -> None:
        """Zero everything except the start time (owner thread, or between runs)."""
        start, start_cpu = self.start_ns, self.start_cpu_ns
        self._zero_counters()
        self.start_ns, self.start_cpu_ns = start, start_cpu
        for h in self.histograms().values():
            h.reset()

    def histograms(self) -> dict[str, Histogram]:
        return {
            "wake_latency": self.wake_latency,
            "sched_latency": self.sched_latency,
            "period_jitter": self.period_jitter,
            "period_jitter_clean": self.period_jitter_clean,
            "compute": self.compute,
        }

    def summary(self, *, bins: bool = False) -> dict[str, Any]:
        """Plain-data summary with stable keys (times in µs).  Not for the loop.

        Keys: ``schema, period_us, cycles, elapsed_s, cpu_pct, missed_own,
        missed_stall, missed_total, stall_events, longest_stall_us,
        max_gap_us, overruns_own, overruns_stall, own_overrun_streak,
        max_own_overrun_streak, period_error_min_us, period_error_max_us,
        faults`` and one ``{count, p50, p99, p99_9, max, mean}`` mapping per
        histogram: ``wake_latency_us, sched_latency_us, period_jitter_us,
        period_jitter_clean_us, compute_us``.  With ``bins=True`` also
        ``bins = {"edges_us": [...], "<histogram>": [counts...]}`` where count
        ``k`` is for ``[edges[k-1], edges[k])`` (first: below ``edges[0]``,
        last: at or above ``edges[-1]``).
        """
        elapsed = self.last_wake_ns - self.start_ns
        snaps = {name: h.snapshot() for name, h in self.histograms().items()}
        out: dict[str, Any] = {
            "schema": SUMMARY_SCHEMA,
            "period_us": round(self.period_ns / 1000.0, 3),
            "cycles": self.cycles,
            "elapsed_s": round(elapsed / NS_PER_S, 6),
            "cpu_pct": round(100.0 * self.cpu_ns / elapsed, 2) if elapsed > 0 else None,
            "missed_own": self.missed_own,
            "missed_stall": self.missed_stall,
            "missed_total": self.missed_own + self.missed_stall,
            "stall_events": self.stall_events,
            "longest_stall_us": round(self.longest_stall_ns / 1000.0, 3),
            "max_gap_us": round(self.max_gap_ns / 1000.0, 3),
            "overruns_own": self.overruns_own,
            "overruns_stall": self.overruns_stall,
            "own_overrun_streak": self.own_overrun_streak,
            "max_own_overrun_streak": self.max_own_overrun_streak,
            "period_error_min_us": round(self.period_error_min_ns / 1000.0, 3),
            "period_error_max_us": round(self.period_error_max_ns / 1000.0, 3),
            "faults": fault_names(self.faults),
        }
        for name, snap in snaps.items():
            out[f"{name}_us"] = snap.stats_us()
        if bins:
            b: dict[str, Any] = {"edges_us": [e / 1000.0 for e in DISPLAY_EDGES_NS]}
            for name, snap in snaps.items():
                b[name] = snap.bins()
            out["bins"] = b
        return out


# --------------------------------------------------------------------------- pacer
class Pacer:
    """Absolute-deadline fixed-rate pacer; see the module doc for the policy.

    Use from one thread::

        pacer.start()                 # optional; first wait() starts it
        while running:
            late_ns = pacer.wait()    # loop path
            ...                       # read, compute, write
            pacer.end_cycle()         # loop path; implied by the next wait()
            if pacer.fault: ...       # latched bitmask, see fault_names()

    Per-cycle values for the loop: ``cycle`` (heartbeat counter, cycles
    served), ``deadline_ns`` (slot being served), ``dt_ns`` (actual time since
    the previous cycle start — use it as the controller's dt), ``missed``
    (deadlines skipped at the last wake).
    """

    __slots__ = (
        "period_ns", "spin_margin_ns", "clock", "stats", "overrun_fault_streak",
        "stall_fault_ns", "cycle", "fault", "deadline_ns", "dt_ns", "missed",
        "_next", "_wake", "_wake_cpu", "_in_cycle", "_own_overrun", "_started",
    )

    def __init__(
        self,
        period_ns: int,
        spin_margin_ns: int = 0,
        clock: Clock | None = None,
        stats: LoopStats | None = None,
        *,
        overrun_fault_streak: int = 5,
        stall_fault_ns: int = NS_PER_S // 2,
    ):
        period_ns = int(period_ns)
        spin_margin_ns = int(spin_margin_ns)
        if period_ns <= 0:
            raise ValueError(f"period_ns must be positive, got {period_ns}")
        if not 0 <= spin_margin_ns < period_ns:
            raise ValueError(f"spin_margin_ns must be in [0, period_ns), got {spin_margin_ns}")
        if overrun_fault_streak < 1:
            raise ValueError("overrun_fault_streak must be >= 1")
        self.period_ns = period_ns
        self.spin_margin_ns = spin_margin_ns
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.stats = stats if stats is not None else LoopStats(period_ns)
        self.overrun_fault_streak = int(overrun_fault_streak)
        self.stall_fault_ns = int(stall_fault_ns)
        self.cycle = 0
        self.fault = 0
        self.deadline_ns = 0
        self.dt_ns = 0
        self.missed = 0
        self._next = 0
        self._wake = 0
        self._wake_cpu = 0
        self._in_cycle = False
        self._own_overrun = False
        self._started = False

    @classmethod
    def from_config(cls, cfg: LoopConfig, clock: Clock | None = None, stats: LoopStats | None = None) -> "Pacer":
        return cls(
            cfg.period_ns,
            cfg.spin_margin_ns,
            clock,
            stats,
            overrun_fault_streak=cfg.overrun_fault_streak,
            stall_fault_ns=cfg.stall_fault_ns,
        )

    @property
    def next_deadline_ns(self) -> int:
        return self._next

    @property
    def healthy(self) -> bool:
        return self.fault == 0

    def start(self) -> None:
        """Arm the first deadline one period from now (not on the loop path)."""
        clock = self.clock
        now = clock.now_ns()
        cpu = clock.cpu_ns()
        self._next = now + self.period_ns
        self._wake = now
        self._wake_cpu = cpu
        self._in_cycle = False
        self._own_overrun = False
        self._started = True
        st = self.stats
        st.start_ns = now
        st.start_cpu_ns = cpu
        st.last_wake_ns = now

    def wait(self) -> int:
        """Loop path: sleep-then-spin to the next deadline; return the lateness (ns).

        The lateness is ``wake - deadline`` of the deadline that was due, so
        after skipped deadlines it is at least one period.
        """
        if not self._started:
            self.start()
        elif self._in_cycle:
            self.end_cycle()
        clock = self.clock
        period = self.period_ns
        deadline = self._next
        entry = clock.now_ns()
        slept = entry < deadline
        wake_target = deadline - self.spin_margin_ns
        if entry < wake_target:
            clock.sleep_until_ns(wake_target)
        wake = clock.spin_until_ns(deadline)
        wake_cpu = clock.cpu_ns()
        late = wake - deadline
        st = self.stats

        stall = False
        missed = 0
        if late >= period:
            missed = late // period
            if self._own_overrun:
                st.missed_own += missed
            else:
                stall = True
                st.missed_stall += missed
                st.stall_events += 1
                if late > st.longest_stall_ns:
                    st.longest_stall_ns = late
            deadline += missed * period
        self.missed = missed

        gap = wake - self._wake
        err = gap - period
        jitter = err if err >= 0 else -err
        st.period_jitter.record(jitter)
        st.wake_latency.record(late)
        if not stall:
            st.period_jitter_clean.record(jitter)
            if slept:
                st.sched_latency.record(late)
        if err < st.period_error_min_ns:
            st.period_error_min_ns = err
        if err > st.period_error_max_ns:
            st.period_error_max_ns = err
        if gap > st.max_gap_ns:
            st.max_gap_ns = gap
        if gap > self.stall_fault_ns:
            self.fault |= FAULT_STALL
            st.faults = self.fault

        self.deadline_ns = deadline
        self._next = deadline + period
        self.dt_ns = gap
        self._wake = wake
        self._wake_cpu = wake_cpu
        self._in_cycle = True
        self.cycle += 1
        st.cycles = self.cycle
        st.last_wake_ns = wake
        st.cpu_ns = wake_cpu - st.start_cpu_ns
        return late

    def end_cycle(self) -> int:
        """Loop path: the cycle's work is done; record and return its compute time (ns)."""
        if not self._in_cycle:
            return 0
        clock = self.clock
        end = clock.now_ns()
        end_cpu = clock.cpu_ns()
        compute = end - self._wake
        period = self.period_ns
        st = self.stats
        st.compute.record(compute)
        own = False
        if compute > period:
            if compute - (end_cpu - self._wake_cpu) < period:
                own = True
                st.overruns_own += 1
                streak = st.own_overrun_streak + 1
                st.own_overrun_streak = streak
                if streak > st.max_own_overrun_streak:
                    st.max_own_overrun_streak = streak
                if streak >= self.overrun_fault_streak:
                    self.fault |= FAULT_OVERRUN_STREAK
                    st.faults = self.fault
            else:
                st.overruns_stall += 1
        else:
            st.own_overrun_streak = 0
        self._own_overrun = own
        self._in_cycle = False
        return compute

    def clear_fault(self) -> bool:
        """Explicit reset edge: clears the latched faults unless the overrun streak persists."""
        if self.stats.own_overrun_streak >= self.overrun_fault_streak:
            return False
        self.fault = 0
        self.stats.faults = 0
        return True

"""The housekeeping thread beside the loop: statistics, throttled warnings, watchdog feeding.

Never on the loop path: it reads counters the loop updates in place.
"""
from __future__ import annotations

import threading
import time
from typing import Any, Callable


# --------------------------------------------------------------------------- housekeeping
class Housekeeping:
    """A background thread that calls ``callback(summary)`` every ``interval_s``.

    ``summary`` comes from ``source()`` (e.g. ``stats.summary``) on this
    thread — never from the loop.  The thread stores the first exception
    raised by ``source`` or ``callback`` and stops; :meth:`check` re-raises it
    in the caller (canopen ``Network.check()``).  Stopping the thread on error
    is deliberate: a dead housekeeping thread stops feeding the systemd
    watchdog, so the service is restarted instead of running unmonitored.

    With ``demote_realtime`` the thread switches itself to SCHED_OTHER when it
    inherited SCHED_FIFO/RR (e.g. from the unit's ``CPUSchedulingPolicy=``),
    so that it never competes with the loop at real-time priority.
    """

    def __init__(
        self,
        source: Callable[[], dict[str, Any]],
        callback: Callable[[dict[str, Any]], None],
        interval_s: float = 1.0,
        *,
        demote_realtime: bool = True,
        name: str = "arcnn-hil-housekeeping",
    ):
        if interval_s <= 0:
            raise ValueError("interval_s must be positive")
        self._source = source
        self._callback = callback
        self.interval_s = float(interval_s)
        self._demote = demote_realtime
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._error: BaseException | None = None
        self.ticks = 0
        self.demoted: bool | None = None

    def start(self) -> "Housekeeping":
        self._thread.start()
        return self

    def _demote_self(self) -> None:
        import os

        try:
            if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
                self.demoted = True
            else:
                self.demoted = False
        except (AttributeError, OSError):
            self.demoted = False

    def _run(self) -> None:
        try:
            if self._demote:
                self._demote_self()
            while not self._stop.wait(self.interval_s):
                self._callback(self._source())
                self.ticks += 1
        except BaseException as exc:  # stored for check(); the thread ends
            self._error = exc

    def stop(self, timeout: float | None = 5.0) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def check(self) -> None:
        """Re-raise the exception that stopped the thread, if any."""
        if self._error is not None:
            raise self._error

    def __enter__(self) -> "Housekeeping":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class Throttle:
    """Allow a message per key at most every ``interval_s`` (ros2_control's *_THROTTLE)."""

    def __init__(self, interval_s: float, now: Callable[[], float] = time.monotonic):
        self.interval_s = float(interval_s)
        self._now = now
        self._last: dict[str, float] = {}
        self.suppressed: dict[str, int] = {}

    def allow(self, key: str = "") -> bool:
        t = self._now()
        last = self._last.get(key)
        if last is None or t - last >= self.interval_s:
            self._last[key] = t
            return True
        self.suppressed[key] = self.suppressed.get(key, 0) + 1
        return False


def loop_warnings(prev: dict[str, Any] | None, cur: dict[str, Any]) -> list[tuple[str, str]]:
    """``(key, message)`` warnings for what changed between two summaries.

    For the housekeeping callback: pass each through a :class:`Throttle` keyed
    by ``key`` and log it.  Keys: ``missed_own``, ``missed_stall``, ``fault``.
    """
    prev = prev or {}
    out: list[tuple[str, str]] = []
    d_own = cur["missed_own"] - prev.get("missed_own", 0)
    d_stall = cur["missed_stall"] - prev.get("missed_stall", 0)
    if d_own > 0:
        out.append((
            "missed_own",
            f"loop overran its {cur['period_us']:.0f} µs period: {d_own} deadline(s) skipped "
            f"(compute p99 {cur['compute_us']['p99']} µs, max {cur['compute_us']['max']} µs, "
            f"streak {cur['own_overrun_streak']})",
        ))
    if d_stall > 0:
        out.append((
            "missed_stall",
            f"machine stall: {d_stall} deadline(s) skipped in "
            f"{cur['stall_events'] - prev.get('stall_events', 0)} stall(s); "
            f"longest so far {cur['longest_stall_us'] / 1000.0:.2f} ms",
        ))
    if cur["faults"] and cur["faults"] != prev.get("faults"):
        out.append(("fault", f"loop timing fault latched: {', '.join(cur['faults'])}"))
    return out

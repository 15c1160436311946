"""Signals of the daemons, from the first line of `arcnn-hil` to the exit.

Before this guard, a daemon installed its handlers only once the bus and the
record were open, some 100-300 ms after exec: a SIGTERM before that killed
the process (exit -15, not README's 0), a SIGINT was a KeyboardInterrupt
traceback, a SIGUSR1 (fault reset) or SIGUSR2 (arm) killed it, and SIGHUP (a
closed terminal or ssh session) killed `control` at any time, also armed,
with the valve left at its last live command.

:func:`guard_start_up` runs first thing in :func:`runtime.cli.main` for the
daemon subcommands (standard library only, so it costs nothing): a stop
signal (SIGTERM, SIGINT, SIGHUP) is remembered and ends the daemon as soon
as its loop starts, with the safe command sent; SIGUSR1/SIGUSR2 before the
loop runs are dropped (no fault is latched yet, and an arm request must not
outlive the moment it was given).  The daemon's own handlers
(:func:`install`) take over and honour a stop remembered before them.
"""
from __future__ import annotations

import signal
import threading

#: The signals that stop a daemon: the valve goes to the safe command, exit 0.
STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
#: Requests that mean something only to a running loop (fault reset, arm).
REQUEST_SIGNALS = (signal.SIGUSR1, signal.SIGUSR2)


class _StartUp:
    stop_signal: int | None = None  # the first stop signal received, if any
    dropped: list[int] = []          # requests received before the loop ran


STATE = _StartUp()


def _on_stop(signum, _frame) -> None:
    if STATE.stop_signal is None:
        STATE.stop_signal = signum


def _on_request(signum, _frame) -> None:
    STATE.dropped.append(signum)


def guard_start_up() -> dict | None:
    """Catch every daemon signal from now on; returns the previous handlers (None off the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    STATE.stop_signal = None
    STATE.dropped = []
    previous = {}
    for sig in STOP_SIGNALS:
        previous[sig] = signal.signal(sig, _on_stop)
    for sig in REQUEST_SIGNALS:
        previous[sig] = signal.signal(sig, _on_request)
    return previous


def restore(previous: dict | None) -> None:
    """Put back what :func:`guard_start_up` replaced (for callers that are not the process)."""
    if previous and threading.current_thread() is threading.main_thread():
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    STATE.stop_signal = None
    STATE.dropped = []


def stop_requested() -> bool:
    """Whether a stop signal arrived during start-up (the daemon ends at once, valve safe)."""
    return STATE.stop_signal is not None


def stop_signal_name() -> str | None:
    return None if STATE.stop_signal is None else signal.Signals(STATE.stop_signal).name


def dropped_names() -> list[str]:
    """The requests dropped during start-up, by name (the daemon logs them)."""
    return [signal.Signals(s).name for s in STATE.dropped]


def install(stop, reset=None, enable=None) -> None:
    """The running daemon's handlers: ``stop()`` on SIGTERM/SIGINT/SIGHUP, ``reset()`` on
    SIGUSR1, ``enable()`` on SIGUSR2 (None: ignore).  A stop during start-up calls ``stop()`` now."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, lambda *_: stop())
    signal.signal(signal.SIGUSR1, (lambda *_: reset()) if reset is not None else signal.SIG_IGN)
    signal.signal(signal.SIGUSR2, (lambda *_: enable()) if enable is not None else signal.SIG_IGN)
    if stop_requested():
        stop()

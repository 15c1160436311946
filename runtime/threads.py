"""The handshake between a loop-side producer and its writer thread (floor 0, standard library only).

Both recorders (drivers/canlog.py, runtime/record/signals.py) run a writer
thread that polls its ring, and that a caller can wake to stop it or to have
everything written now.  This is that protocol, once: ``stop`` and
``request_flush`` come from the caller's thread (never the loop path), the
rest from the writer thread.
"""
from __future__ import annotations

import threading


class WriterHandshake:
    """Stop and flush requests to a polling writer thread, and its answer to a flush."""

    __slots__ = ("_stop", "_wake", "_flush_request", "_flush_done")

    def __init__(self) -> None:
        self._stop = threading.Event()
        self._wake = threading.Event()  # set by stop and flush requests: no waiting for the poll
        self._flush_request = threading.Event()
        self._flush_done = threading.Event()

    # -- the writer thread -----------------------------------------------------------
    def wait(self, poll_s: float) -> bool:
        """Sleep until the poll interval ends or a request wakes us; True once stop was asked."""
        self._wake.wait(poll_s)
        self._wake.clear()
        return self._stop.is_set()

    def flush_requested(self) -> bool:
        return self._flush_request.is_set()

    def flush_served(self) -> None:
        self._flush_request.clear()
        self._flush_done.set()

    def release(self) -> None:
        """The writer is gone (stopped or failed): nobody may wait for a flush any longer."""
        self._flush_done.set()

    # -- the caller's thread ---------------------------------------------------------
    def request_flush(self, timeout_s: float) -> bool:
        """Ask for everything to be written now; True when the writer answered within ``timeout_s``."""
        self._flush_done.clear()
        self._flush_request.set()
        self._wake.set()
        return self._flush_done.wait(timeout_s)

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()

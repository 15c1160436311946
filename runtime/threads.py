"""The handshake between a loop-side producer and its writer thread (floor 0, standard library only).

Both recorders (drivers/canlog.py, runtime/record/signals.py) run a writer
thread that polls its ring, and that a caller can wake to stop it or to have
everything written now.  This is that protocol, once: ``stop`` and
``request_flush`` come from the caller's thread (never the loop path), the
rest from the writer thread.  :class:`PollingWriter` is the writer thread's
loop around it, and the caller's ``flush``/``check``/stop, which both
recorders inherit.
"""
from __future__ import annotations

import threading
import time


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


class PollingWriter:
    """The writer-thread half both recorders share: the poll loop, flush, check and the stop.

    A subclass sets ``flush_interval_s``, ``fsync_interval_s``, ``poll_s``,
    ``path``, ``error`` (None) and ``_cap`` (its ring's capacity; -1 makes
    every later ``put`` count as dropped), calls :meth:`_start_writer_thread`,
    and says what to do:

    - ``_on_wake()``: at every wake-up (the CAN log drains its ring into the
      file writer each poll);
    - ``_write_due()``: True when the ring holds enough to write before the
      flush interval is up;
    - ``_write_out(fsync)``: write what is there and hand it to the kernel;
      ``fsync`` when the fsync interval is up.

    What it is, for messages: :attr:`WHAT`.
    """

    WHAT = "writer"

    def _start_writer_thread(self, name: str, start: bool) -> None:
        self._handshake = WriterHandshake()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        if start:
            self._thread.start()

    def _on_wake(self) -> None:
        pass

    def _write_due(self) -> bool:
        return False

    def _write_out(self, fsync: bool) -> None:
        raise NotImplementedError

    def _run(self) -> None:
        mono = time.monotonic
        handshake = self._handshake
        next_flush = mono() + self.flush_interval_s
        last_fsync = mono()
        try:
            while True:
                stopping = handshake.wait(self.poll_s)
                self._on_wake()
                now = mono()
                requested = handshake.flush_requested()
                if stopping:
                    break
                if requested or now >= next_flush or self._write_due():
                    fsync = self.fsync_interval_s > 0 and now - last_fsync >= self.fsync_interval_s
                    self._write_out(fsync)
                    if fsync:
                        last_fsync = now
                    next_flush = now + self.flush_interval_s
                    if requested:
                        handshake.flush_served()
        except BaseException as exc:  # noqa: BLE001 - stored for check(); the loop must not see it
            self.error = exc
            self._cap = -1  # every later put() counts as dropped
        finally:
            handshake.release()

    # -- the caller's thread (not the loop path) ---------------------------------------

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Ask the writer thread to write what is in the ring now and hand it to the kernel; wait for it."""
        if not self._thread.is_alive():
            return False
        return self._handshake.request_flush(timeout_s) and self.error is None

    def check(self) -> None:
        """Re-raise the writer thread's exception, if it stopped on one."""
        if self.error is not None:
            raise RuntimeError(f"{self.WHAT} {self.path}: writer stopped: {self.error!r}") from self.error

    def _stop_writer_thread(self, timeout_s: float) -> bool:
        """Stop the thread (it writes what it holds first); False when it is still busy after
        ``timeout_s`` -- it then still owns the file, and the ring takes no more."""
        if self._thread.is_alive():
            self._handshake.stop()
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                self.error = self.error or TimeoutError(f"writer thread still busy after {timeout_s} s")
                self._cap = -1
                return False
        return True

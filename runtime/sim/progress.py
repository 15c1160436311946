"""A progress bar for long work (`sim`): runs done, elapsed, remaining; on stderr, terminals only.

``Progress(total)`` is the callback :func:`runtime.sim.runs.run_many` takes
(``progress(done, total)``).  A thread redraws the line twice a second so the
elapsed time moves while a run is still going; the remaining time is the
mean time per finished run times the runs left (wall time, so parallel
workers are accounted for).  Off when the stream is not a terminal (logs,
pipes, CI) or with ``enabled=False`` (``sim --quiet``): then it does nothing.
"""
from __future__ import annotations

import sys
import threading
import time


def _clock(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


def render(done: int, total: int, elapsed_s: float, width: int = 24, label: str = "runs") -> str:
    """One line: ``[#####.....] 5/12 runs  0:23 elapsed, ~0:31 left``."""
    frac = done / total if total else 1.0
    filled = int(round(width * frac))
    bar = "#" * filled + "." * (width - filled)
    if done >= total:
        left = "done"
    elif done:
        left = f"~{_clock(elapsed_s / done * (total - done))} left"
    else:
        left = "? left"
    return f"[{bar}] {done}/{total} {label}  {_clock(elapsed_s)} elapsed, {left}"


class Progress:
    """Callable ``progress(done, total)``; draws on ``stream`` when it is a terminal."""

    def __init__(self, total: int, *, stream=None, enabled: bool | None = None, label: str = "runs",
                 interval_s: float = 0.5, clock=time.monotonic):
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = enabled and total > 0
        self.total = total
        self.done = 0
        self.label = label
        self.clock = clock
        self.t0 = clock()
        self.interval_s = interval_s
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = None
        self._width = 0
        if self.enabled:
            self._draw()
            self._thread = threading.Thread(target=self._tick, name="sim-progress", daemon=True)
            self._thread.start()

    def _draw(self) -> None:
        line = render(self.done, self.total, self.clock() - self.t0, label=self.label)
        with self._lock:
            pad = " " * max(0, self._width - len(line))
            self.stream.write("\r" + line + pad)
            self.stream.flush()
            self._width = len(line)

    def _tick(self) -> None:
        while not self._stop.wait(self.interval_s):
            self._draw()

    def __call__(self, done: int, total: int | None = None) -> None:
        self.done = done
        if total is not None:
            self.total = total
        if not self.enabled:
            return
        self._draw()
        if done >= self.total:
            self.close()

    def close(self) -> None:
        """Stop redrawing and end the line (idempotent)."""
        if not self.enabled or self._stop.is_set():
            return
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(2.0)
        with self._lock:
            self.stream.write("\n")
            self.stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

"""The link contract every node speaks, and an in-memory fake of it for tests.

A node (controller or emulator) never sees a ``can.Message``: it sends
``(can_id, bytes)`` and receives ``(can_id, bytes, t_rx_ns)`` through an object
that meets :class:`Link`.  :class:`drivers.bus.CanLink` is the one over
python-can; :class:`FakeLink` pairs two nodes in memory with no python-can at
all, and the replay tape (runtime/sim/replay.py) is a third.

Loop-path methods (``send``, ``recv``, ``drain``, ``clock_ns``) must be
real-time safe: no logging, no blocking beyond the timeout, never raising for
bus trouble (a failed send returns False).  The bus-health attributes are
plain reads, updated by whoever decodes the bus's error frames.
"""
from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable


@runtime_checkable
class Link(Protocol):
    """What a node needs of a bus."""

    bus_off: bool        # the controller went bus-off (from error frames)
    error_passive: bool  # the controller is error-passive
    bus_errors: int      # bus-error frames seen so far (a monotonic counter)

    def clock_ns(self) -> int:
        """The receive clock (CLOCK_MONOTONIC on a rig, simulated in lockstep)."""

    def send(self, can_id: int, data: bytes, timeout_s: float | None = None) -> bool:
        """Send one frame; False if it could not be sent within the timeout."""

    def recv(self, timeout_s: float) -> tuple[int, bytes, int] | None:
        """The next accepted frame ``(can_id, data, t_rx_ns)``, or None after ``timeout_s``."""

    def drain(self, handler: Callable[[int, bytes, int], Any], max_frames: int) -> int:
        """Hand every frame already waiting (at most ``max_frames``) to ``handler``; never waits."""


class FakeLink:
    """One end of an in-memory point-to-point link (see :meth:`pair`); never waits, single-threaded.

    Frames sent on one end arrive at the other end's queue, stamped with the
    receiver's clock at send time; ``rx_ids`` filters like a CanLink's.
    ``fail_sends`` makes the next sends fail (tests of transmit faults).
    """

    def __init__(self, clock_ns: Callable[[], int] = time.monotonic_ns, rx_ids=None):
        self.clock_ns = clock_ns
        self.rx_ids = None if rx_ids is None else frozenset(rx_ids)
        self.queue: deque[tuple[int, bytes, int]] = deque()
        self.peer: FakeLink | None = None
        self.bus_off = False
        self.error_passive = False
        self.bus_errors = 0
        self.fail_sends = 0
        self.tx_frames = self.rx_frames = self.tx_errors = 0
        self.closed = False

    @classmethod
    def pair(cls, clock_ns: Callable[[], int] = time.monotonic_ns, rx_a=None, rx_b=None) -> tuple[FakeLink, FakeLink]:
        a, b = cls(clock_ns, rx_a), cls(clock_ns, rx_b)
        a.peer, b.peer = b, a
        return a, b

    def send(self, can_id: int, data: bytes, timeout_s: float | None = None) -> bool:
        if self.fail_sends or self.closed or self.peer is None:
            self.fail_sends = max(0, self.fail_sends - 1)
            self.tx_errors += 1
            return False
        self.tx_frames += 1
        peer = self.peer
        if peer.rx_ids is None or can_id in peer.rx_ids:
            peer.queue.append((can_id, bytes(data), peer.clock_ns()))
        return True

    def recv(self, timeout_s: float = 0.0) -> tuple[int, bytes, int] | None:
        if self.queue:
            self.rx_frames += 1
            return self.queue.popleft()
        return None

    def drain(self, handler: Callable[[int, bytes, int], Any], max_frames: int) -> int:
        n = 0
        while n < max_frames and self.queue:
            handler(*self.recv())
            n += 1
        return n

    def close(self) -> None:
        self.closed = True

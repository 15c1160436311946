"""``arcnn_inproc``: a project-owned in-process CAN bus, a python-can interface.

Registered through the ``can.interface`` entry point (pyproject.toml), so
``can.Bus(interface="arcnn_inproc", channel="x")`` opens it like any other
interface and ``can.interfaces.VALID_INTERFACES`` lists it once the package is
installed (``pip install -e .``).

Semantics are those of python-can's ``virtual`` for what this project uses:

* channels are names (any hashable) within one process; every *other* bus on
  the channel receives each frame sent, the sender only with
  ``receive_own_messages=True`` (its echo has ``is_rx=False``);
* ``rx_queue_size`` 0 (default) is an unbounded receive queue; N > 0 bounds it,
  and :meth:`InProcessBus.send` then waits up to ``timeout`` for room and
  raises :class:`can.CanOperationError` (as ``VirtualBus`` does) if some
  receiver still had none.  The frame is delivered to the others all the same;
* each receiver gets its own :class:`can.Message` with its own ``bytearray``
  copy of the data; ``channel`` is the channel name;
* a closed bus raises :class:`can.CanOperationError` on send and recv.
* a bus dropped without ``shutdown()`` is shut down when it is collected
  (``BusABC.__del__``, with python-can's warning) and leaves the channel: the
  channel holds each bus's receiving end, never the bus itself;
* ``recv`` refuses a negative timeout with ValueError.

What it does differently, and why (the lockstep simulation sends 4 and reads
8 frames a cycle through this path; VirtualBus spends ~40 µs a cycle on it):

* **No ``copy.deepcopy``.**  The per-receiver copy is built slot by slot on
  ``Message.__new__`` (about 0.3 µs against 4 µs).
* **No exception for an empty poll.**  The receive queue is a
  ``collections.deque``; ``recv(0)`` on an empty queue is two attribute loads
  and returns None.  ``queue.Queue.get`` raises and catches ``queue.Empty``.
* **No clock on the fast path.**  ``recv`` is overridden: ``BusABC.recv``
  calls ``time.time()`` on every call, and again after a filtered-out frame.
  Here ``time.monotonic()`` is read only when a call has to wait (timeout > 0
  and the queue empty, or a bounded queue full).
* **Timestamps.**  :meth:`~InProcessBus.send` (the python-can API) stamps each
  frame with ``timestamp_clock()`` (default ``time.time``) as ``VirtualBus``
  does, since python-can's ``Message.timestamp`` is the receipt time (a
  ``can.Logger`` on the channel writes it; a fresh ``can.Message`` has 0.0);
  ``preserve_timestamps=True`` keeps the sender's instead, which spares that
  clock read.  :meth:`~InProcessBus.send_data`, CanLink's lockstep path, reads
  no clock: its frames carry 0.0 unless ``preserve_timestamps=False`` was
  given explicitly (``drivers.bus.CanLink`` stamps receipt with its own,
  possibly simulated, clock and never reads ``Message.timestamp``).
* **Filters act on delivery**, like kernel or adapter filters: a frame that
  matches none of a receiver's ``can_filters`` is never queued for it (the
  sender's thread tests it), so it takes no queue room and ``recv(0)`` returns
  the next *wanted* frame instead of None.  Frames already queued when
  :meth:`~can.BusABC.set_filters` changes the filters stay queued (as in a
  socket buffer).  Match rule as ``BusABC._matches_filters``.
* **Sends never block forever.**  ``timeout=None`` on a full bounded queue
  waits at most ``max_send_timeout`` (default 1 s), then raises; so do NaN
  and longer timeouts (``VirtualBus`` spins for ever on NaN).  The timeout
  is one deadline for the whole send, not one per receiver as in VirtualBus.
* ``recv`` does not log each frame at python-can's level 9.

Threads: one sending and one reading thread per bus (several buses of a
channel may send from their own threads at once).  The wake-up protocol
without a lock on the fast path is explained in :meth:`InProcessBus.send`.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Hashable
from typing import Any

from can import CanOperationError, Message
from can.bus import BusABC, CanProtocol

__all__ = ["INPROC_INTERFACE", "InProcessBus", "channels"]

#: The python-can interface name (``[project.entry-points."can.interface"]``).
INPROC_INTERFACE = "arcnn_inproc"

_new_message = Message.__new__
_monotonic = time.monotonic
_TIMEOUT_MAX = threading.TIMEOUT_MAX


class _Channel:
    """The receiving ends of the buses on one channel name; ``members`` is replaced,
    never mutated, so a sender iterates a snapshot without taking a lock."""

    __slots__ = ("name", "members")

    def __init__(self, name: Hashable):
        self.name = name
        self.members: tuple[_Endpoint, ...] = ()


class _Endpoint:
    """A bus's receiving end: what senders on the channel touch.

    The channel holds endpoints, not buses, and an endpoint holds no reference
    to its bus: a bus its user drops without :meth:`~InProcessBus.shutdown` is
    collected like any object, and ``BusABC.__del__`` then shuts it down
    (with python-can's "was not properly shut down" warning), so it leaves the
    channel -- as ``virtual``'s buses do.  Otherwise frames would pile up in a
    queue nobody reads, and a bounded one would make every sender wait and raise.
    """

    __slots__ = ("queue", "accept", "maxlen", "open", "lock", "not_empty", "not_full",
                 "rx_waiting", "tx_waiting", "spare")

    def __init__(self, maxlen: int):
        self.queue: deque[Message] = deque()
        self.accept: tuple | None = None
        self.maxlen = maxlen
        self.open = True
        self.lock = threading.Lock()
        self.not_empty = threading.Condition(self.lock)
        self.not_full = threading.Condition(self.lock)
        self.rx_waiting = False  # the reader is (about to be) in not_empty.wait
        self.tx_waiting = 0      # senders in not_full.wait
        # Received Messages whose reader is done with them, for send_data to fill in
        # again instead of allocating (drivers.bus.CanLink hands back the
        # standard data frames it took from the queue, which it never lets out:
        # nodes see (can_id, bytes, t_rx_ns)).  Only ever filled by such a reader.
        self.spare: list[Message] = []

    def wake_reader(self) -> None:
        with self.lock:
            self.not_empty.notify()

    def wake_senders(self) -> None:
        with self.lock:
            self.not_full.notify_all()

    def offer(self, msg: Message) -> bool:
        """Append to this (bounded) queue if there is room; never waits."""
        with self.lock:
            if len(self.queue) >= self.maxlen:
                return False
            self.queue.append(msg)
            if self.rx_waiting:
                self.not_empty.notify()
            return True

    def put_before(self, msg: Message, deadline: float) -> bool:
        """Wait until ``deadline`` (monotonic s) for room in this bounded queue; True if queued.

        A receiver shut down meanwhile counts as delivered (it left the bus).
        """
        q = self.queue
        with self.lock:
            self.tx_waiting += 1  # before the re-check: see InProcessBus.recv
            try:
                while len(q) >= self.maxlen and self.open:
                    left = deadline - _monotonic()
                    if left <= 0:
                        return False
                    self.not_full.wait(left)
            finally:
                self.tx_waiting -= 1
            if self.open:
                q.append(msg)
                if self.rx_waiting:
                    self.not_empty.notify()
            return True


#: Open channels by name (tests look here to see that shutdown left nothing behind).
channels: dict[Hashable, _Channel] = {}
_channels_lock = threading.Lock()


#: A filter without an ``extended`` key applies to both kinds of ID.
_EITHER_KIND = object()


def _compile_filters(filters) -> tuple[tuple[int, int, Any], ...] | None:
    """``can_filters`` dicts -> ``(can_id & mask, mask, extended or _EITHER_KIND)`` tuples; None accepts all."""
    if not filters:
        return None
    return tuple(
        (int(f["can_id"]) & int(f["can_mask"]), int(f["can_mask"]), f["extended"] if "extended" in f else _EITHER_KIND)
        for f in filters
    )


def _accepts(accept: tuple[tuple[int, int, Any], ...], can_id: int, extended: bool) -> bool:
    # BusABC._matches_filters: a present "extended" must equal the frame's kind
    # (so "extended": None matches no frame), an absent one matches both.
    for masked_id, mask, ext in accept:
        if (ext is _EITHER_KIND or ext == extended) and can_id & mask == masked_id:
            return True
    return False


class InProcessBus(BusABC):
    """A CAN bus between threads of one process (interface ``arcnn_inproc``).

    :param channel: any hashable; buses with equal channels see each other's frames.
    :param receive_own_messages: also queue this bus's own frames (``is_rx=False``).
    :param rx_queue_size: 0 unbounded; N > 0: at most N frames wait, senders wait then raise.
    :param preserve_timestamps: None (default): :meth:`send` stamps ``timestamp_clock()``
        at send (as ``virtual``), :meth:`send_data` leaves 0.0 and reads no clock; True:
        :meth:`send` keeps the sent message's ``timestamp``; False: both stamp.
    :param timestamp_clock: the clock that stamps frames (seconds, default ``time.time``).
    :param max_send_timeout: the longest any send waits for room (also for ``timeout=None``).
    :param protocol: reported by :attr:`protocol`; ``fd=True`` means ``CanProtocol.CAN_FD``.
        Like ``virtual``, the bus carries classic and FD frames either way.
    :param can_filters: python-can filters, applied on delivery (see the module doc).
    :param kwargs: other interfaces' arguments (``bitrate``, ...) are accepted and ignored, as by ``virtual``.
    """

    def __init__(
        self,
        channel: Hashable = "channel-0",
        can_filters=None,
        receive_own_messages: bool = False,
        rx_queue_size: int = 0,
        preserve_timestamps: bool | None = None,
        timestamp_clock: Callable[[], float] = time.time,
        max_send_timeout: float = 1.0,
        protocol: CanProtocol = CanProtocol.CAN_20,
        fd: bool = False,
        **kwargs: Any,
    ) -> None:
        rx_queue_size = int(rx_queue_size)
        if rx_queue_size < 0:
            raise ValueError(f"rx_queue_size must be >= 0, got {rx_queue_size}")
        if not max_send_timeout > 0:
            raise ValueError(f"max_send_timeout must be > 0 s, got {max_send_timeout}")
        self.channel_id = channel
        self.channel_info = f"In-process bus channel {channel!r}"
        self.receive_own_messages = bool(receive_own_messages)
        # send() stamps unless asked to keep the sender's timestamp; send_data (the lockstep
        # path) only when stamping was asked for explicitly, so that it reads no clock.
        self.preserve_timestamps = bool(preserve_timestamps)
        self._data_frames_kept = preserve_timestamps is not False
        self._timestamp_clock = timestamp_clock
        self.max_send_timeout = float(max_send_timeout)
        self._can_protocol = CanProtocol.CAN_FD if fd and protocol is CanProtocol.CAN_20 else protocol
        self._open = False
        # Our receiving end (see _Endpoint); the queue and the spare Messages are also
        # kept here, so that recv and drivers.bus.CanLink reach them in one load.
        self._rx = rx = _Endpoint(rx_queue_size)
        self._queue = rx.queue
        self.spare = rx.spare
        self._members_seen: tuple | None = None  # send_data's receivers were listed for these members
        self._targets: tuple = ()
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        with _channels_lock:
            ch = channels.get(channel)
            if ch is None:
                ch = channels[channel] = _Channel(channel)
            ch.members = (*ch.members, rx)
        self._channel = ch
        self._open = True

    # -- filters ------------------------------------------------------------------------

    def _apply_filters(self, filters) -> None:
        # One attribute assignment: a sender on another thread sees the old or the new tuple.
        self._rx.accept = _compile_filters(filters)

    # -- send ---------------------------------------------------------------------------

    def send(self, msg: Message, timeout: float | None = None) -> None:
        """Queue a copy of ``msg`` for every other bus on the channel (and this one if
        ``receive_own_messages``).

        Unbounded queues: append, then wake the reader only if it said it is
        waiting.  The reader sets its endpoint's ``rx_waiting`` under its lock *before* it
        looks at the queue a last time, so either it sees the frame or we see
        the flag; when we see it, taking the lock waits until the reader is
        inside ``wait`` (which releases the lock), so the notify is not lost.

        Bounded queues: the capacity check and append are under the receiver's
        lock (several senders); if full, wait for room until one deadline for
        the whole send (``timeout``, None = ``max_send_timeout``, capped by it),
        then raise :class:`can.CanOperationError` naming how many receivers
        missed the frame.
        """
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")
        timestamp = msg.timestamp if self.preserve_timestamps else self._timestamp_clock()
        can_id = msg.arbitration_id
        extended = msg.is_extended_id
        data = msg.data
        name = self.channel_id
        deadline = None
        missed = 0
        own = self._rx
        for rx in self._channel.members:
            if rx is own:
                if not self.receive_own_messages:
                    continue
                is_rx = False
            else:
                is_rx = True
            accept = rx.accept
            if accept is not None and not _accepts(accept, can_id, extended):
                continue
            copy = _new_message(Message)
            copy.timestamp = timestamp
            copy.arbitration_id = can_id
            copy.is_extended_id = extended
            copy.is_remote_frame = msg.is_remote_frame
            copy.is_error_frame = msg.is_error_frame
            copy.channel = name
            copy.dlc = msg.dlc
            copy.data = bytearray(data)
            copy.is_fd = msg.is_fd
            copy.is_rx = is_rx
            copy.bitrate_switch = msg.bitrate_switch
            copy.error_state_indicator = msg.error_state_indicator
            if not rx.maxlen:
                rx.queue.append(copy)
                if rx.rx_waiting:
                    rx.wake_reader()
            elif not rx.offer(copy):
                if deadline is None:
                    deadline = _monotonic() + self._send_wait(timeout)
                if not rx.put_before(copy, deadline):
                    missed += 1
        if missed:
            raise CanOperationError(
                f"Could not send message to {missed} recipient(s) on channel {name!r}: receive queue full")

    def send_data(self, can_id: int, data, is_fd: bool = False, timeout: float | None = None) -> None:
        """:meth:`send` of a standard-ID data frame given as ``(can_id, data)``, for :class:`drivers.bus.CanLink`.

        The same delivery as ``send(Message(arbitration_id=can_id, data=data,
        is_extended_id=False, is_fd=is_fd))`` -- each receiver gets its own
        :class:`can.Message` with its own ``bytearray`` -- without filling in a
        sender's Message first and reading its twelve fields back (the
        lockstep loop sends four frames a cycle).  Timestamp: 0.0 (a fresh
        Message's; no clock is read) unless the bus was opened with
        ``preserve_timestamps=False``, then ``timestamp_clock()``.
        The receivers (every other bus of the channel, and this one with
        ``receive_own_messages``) are listed again only when the channel's
        members change; filters are looked at on every frame.
        Raises as :meth:`send` does.
        """
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")
        members = self._channel.members
        if members is not self._members_seen:
            own, mine = self.receive_own_messages, self._rx
            self._targets = tuple((rx, rx is not mine) for rx in members if own or rx is not mine)
            self._members_seen = members
        timestamp = 0.0 if self._data_frames_kept else self._timestamp_clock()
        dlc = len(data)
        missed = 0
        deadline = None
        for rx, is_rx in self._targets:
            accept = rx.accept
            if accept is not None and not _accepts(accept, can_id, False):
                continue
            try:
                # A Message this receiver's CanLink is done with (see ``spare``): a
                # standard data frame of this channel, so those four fields hold.
                copy = rx.spare.pop()
            except IndexError:
                copy = _new_message(Message)
                copy.is_extended_id = False
                copy.is_remote_frame = False
                copy.is_error_frame = False
                copy.channel = self.channel_id
            copy.timestamp = timestamp
            copy.arbitration_id = can_id
            copy.dlc = dlc
            copy.data = bytearray(data)
            copy.is_fd = is_fd
            copy.is_rx = is_rx
            copy.bitrate_switch = False
            copy.error_state_indicator = False
            if not rx.maxlen:
                rx.queue.append(copy)
                if rx.rx_waiting:
                    rx.wake_reader()
            elif not rx.offer(copy):
                if deadline is None:
                    deadline = _monotonic() + self._send_wait(timeout)
                if not rx.put_before(copy, deadline):
                    missed += 1
        if missed:
            raise CanOperationError(f"Could not send message to {missed} recipient(s) on channel "
                                    f"{self.channel_id!r}: receive queue full")

    def _send_wait(self, timeout: float | None) -> float:
        """How long a send may wait for room: ``timeout`` within [0, ``max_send_timeout``];
        None, NaN and anything beyond the cap (inf) wait ``max_send_timeout``."""
        if timeout is None or not timeout <= self.max_send_timeout:  # NaN fails every comparison
            return self.max_send_timeout
        return max(timeout, 0.0)

    # -- receive ------------------------------------------------------------------------

    def recv(self, timeout: float | None = None) -> Message | None:
        """The next queued frame, or None after ``timeout`` s (0 polls; None waits for ever).

        Overrides ``BusABC.recv``: filters were applied on delivery, so there is
        nothing to skip, and no clock is read unless the call has to wait.
        Raises :class:`can.CanOperationError` on a closed bus, ValueError for a
        negative or NaN timeout (as ``virtual``, whose ``queue.Queue.get`` refuses
        a negative one); a timeout beyond ``threading.TIMEOUT_MAX`` (inf) waits for ever.
        """
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")
        q = self._queue
        if q and (timeout is None or timeout >= 0):
            msg = q.popleft()  # one reader: the queue cannot have emptied since the test
            rx = self._rx
            if rx.tx_waiting:
                rx.wake_senders()
            return msg
        if timeout is not None and timeout <= 0:
            if timeout < 0:
                raise ValueError(f"recv timeout must be >= 0 s or None, got {timeout}")
            return None
        return self._wait_recv(timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        # The BusABC hook, for callers that use it directly; recv does not go through it.
        return self.recv(timeout), True

    def _wait_recv(self, timeout: float | None) -> Message | None:
        if timeout is not None:
            if timeout != timeout:  # NaN: Condition.wait(nan) returns at once, the loop would spin
                raise ValueError(f"recv timeout must be a number of seconds or None, got {timeout}")
            if timeout >= _TIMEOUT_MAX:  # inf, 1e10: more than a lock can wait, i.e. for ever
                timeout = None
        rx = self._rx
        q = rx.queue
        with rx.lock:
            rx.rx_waiting = True  # before the last look at the queue: see send
            try:
                if not q:
                    end = None if timeout is None else _monotonic() + timeout
                    while not q and rx.open:
                        if end is None:
                            rx.not_empty.wait()
                        else:
                            left = end - _monotonic()
                            if left <= 0:
                                return None
                            rx.not_empty.wait(left)
            finally:
                rx.rx_waiting = False
            if not rx.open:
                raise CanOperationError("Bus closed while waiting to receive")
            msg = q.popleft()
            if rx.tx_waiting:
                rx.not_full.notify_all()
            return msg

    def flush_tx_buffer(self) -> None:
        """Nothing to discard: :meth:`send` hands each frame to its receivers before it returns.

        (``BusABC`` and ``virtual`` raise ``NotImplementedError``; tools that flush
        before a shutdown, as a rig's socketcan bus allows, work here too.)
        """
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")

    # -- life cycle ---------------------------------------------------------------------

    def shutdown(self) -> None:
        """Leave the channel (dropping it when it is empty) and wake waiting threads; idempotent.

        Also run by ``BusABC.__del__`` for a bus dropped without it (see :class:`_Endpoint`).
        """
        super().shutdown()
        if not self._open:
            return
        rx = self._rx
        with _channels_lock:
            ch = self._channel
            ch.members = tuple(m for m in ch.members if m is not rx)
            if not ch.members and channels.get(ch.name) is ch:
                del channels[ch.name]
        self._open = False
        with rx.lock:
            rx.open = False
            rx.not_empty.notify_all()
            rx.not_full.notify_all()

    @staticmethod
    def _detect_available_configs() -> list[dict[str, Any]]:
        """The channels open now, and one that no bus uses (there is no hardware to find).

        As ``VirtualBus`` (which adds a random unused one): a bus can be opened on any
        name, so the list is never empty and its last entry opens a bus of its own.
        """
        with _channels_lock:
            names = list(channels)
        n = 0
        while f"channel-{n}" in names:
            n += 1
        names.append(f"channel-{n}")
        return [{"interface": INPROC_INTERFACE, "channel": name} for name in names]

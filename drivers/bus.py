"""The CAN link: python-can behind ``send(can_id, data)`` / ``recv() -> (can_id, data, t_rx_ns)``.

:func:`open_link` builds a ``can.Bus`` from a :class:`BusConfig` (always with
``ignore_config=True``, so ``~/.canrc`` or ``CAN_*`` variables cannot retarget
a rig) and wraps it in a :class:`CanLink`.  Nothing above ``drivers/`` sees a
``can.Message``.

Per-interface arguments (python-can 4.6; checked in its source):

* ``virtual``: one process only; ``bitrate``, ``fd`` and ``data_bitrate`` are
  swallowed by ``**kwargs`` and ignored, so they are not passed; FD is
  requested with ``protocol=CanProtocol.CAN_FD``.  ``VirtualBus.send`` puts
  a deep copy into each receiver's queue and, with a bounded queue
  (``kwargs: {rx_queue_size: N}``), blocks up to the timeout and then raises
  — hence the mandatory send timeout.
* ``arcnn_inproc`` (:mod:`drivers.inproc`, our own, registered through the
  ``can.interface`` entry point): treated like ``virtual`` (no bitrate, FD
  as ``protocol``, same ``rx_queue_size`` kwarg).  Its python-can filters
  act on delivery, but it is not in :data:`KERNEL_FILTERING`: the link's
  frozenset lookup is cheaper than python-can filter dicts, and in lockstep
  nearly every frame is wanted.
* ``udp_multicast``: no bitrate; ``fd`` defaults to **True** there, so it is
  always passed explicitly; ``receive_own_messages=True`` raises
  ``NotImplementedError`` (refused in :class:`BusConfig`); a bus receives its
  own frames anyway (IP multicast loopback), which the software ID filter of
  :meth:`CanLink.recv` drops.  Needs ``msgpack`` (python-can's ``multicast``
  extra).  IPv4 groups work on ``lo`` in a private network namespace with a
  ``224.0.0.0/4 dev lo`` route; the IPv6 default group does not.
* ``socketcan``: bitrate is a property of the kernel interface (``ip link set
  can0 type can bitrate ...``), so it is not passed; ``fd`` is.  Error frames
  are requested explicitly (``ignore_rx_error_frames=False``: python-can then
  sets ``CAN_RAW_ERR_FILTER`` to every error class; the kernel delivers error
  frames beside the ID filters, not through them).  python-can's socketcan
  never changes ``BusABC.state``: bus-off and error-passive are only seen in
  those error frames.
* any other interface gets ``bitrate`` (and ``data_bitrate`` with FD).

``kwargs`` in the config adds interface-specific arguments verbatim.

Bus load (:func:`bus_load_pct`) uses the worst-case frame length of classic
CAN with an 11-bit ID (Davis et al., "CAN schedulability analysis: refuted,
revisited and revised", 2007)::

    bits(DLC) = 47 + 8*DLC + floor((34 + 8*DLC - 1) / 4)

47 bits of frame overhead (SOF, ID, RTR, IDE, r0, DLC, CRC, delimiters, ACK,
EOF and the 3-bit interframe space) plus the data, plus the worst-case stuff
bits over the 34 + 8*DLC bits that are subject to stuffing.  An 8-byte frame
is 135 bits, a 1-byte frame 65 bits.  CAN FD is not modelled (refused).

Error frames (linux/can/error.h; python-can delivers them as
``Message(is_error_frame=True)`` with the error classes in ``arbitration_id``
and the details in ``data``) are decoded by :meth:`CanLink.recv` into the
link's error state, see :class:`CanLink`.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import Any

import can

from drivers import BusOpenError
# The section's dataclass lives in a module without python-can (start-up cost);
# re-exported here, where it always was.
from drivers.busconfig import IN_PROCESS_INTERFACES, BusConfig
from drivers.inproc import INPROC_INTERFACE, InProcessBus

__all__ = [
    "BusConfig",
    "CanLink",
    "open_link",
    "frame_bits",
    "bus_load_pct",
    "check_bus_load",
    "live_links",
    "INTERFACES",
    "ERROR_ACTIVE",
    "ERROR_WARNING",
    "ERROR_PASSIVE",
    "BUS_OFF",
    "ERROR_STATE_NAMES",
    "CAN_ERR_TX_TIMEOUT",
    "CAN_ERR_LOSTARB",
    "CAN_ERR_CRTL",
    "CAN_ERR_PROT",
    "CAN_ERR_TRX",
    "CAN_ERR_ACK",
    "CAN_ERR_BUSOFF",
    "CAN_ERR_BUSERROR",
    "CAN_ERR_RESTARTED",
    "CAN_ERR_CNT",
    "CAN_ERR_CRTL_RX_WARNING",
    "CAN_ERR_CRTL_TX_WARNING",
    "CAN_ERR_CRTL_RX_PASSIVE",
    "CAN_ERR_CRTL_TX_PASSIVE",
    "CAN_ERR_CRTL_ACTIVE",
    "INPROC_INTERFACE",
    "IN_PROCESS_INTERFACES",
]

#: Interface names python-can knows (``can.interfaces.VALID_INTERFACES``); includes
#: ``arcnn_inproc`` once this package is installed (its entry point is read there).
INTERFACES: tuple[str, ...] = tuple(sorted(can.interfaces.VALID_INTERFACES))

# Interfaces whose constructor ignores (or has no) bitrate argument.
_NO_BITRATE = frozenset({"virtual", INPROC_INTERFACE, "udp_multicast", "socketcan"})
# In-process interfaces: FD is a ``protocol`` argument, there is no ``fd``.
_IN_PROCESS = frozenset({"virtual", INPROC_INTERFACE})
# Interfaces whose send() is done with the Message when it returns (it is copied
# into each receiver's queue, or serialised into a socket): CanLink reuses one.
_REUSES_TX_MESSAGE = frozenset({"virtual", INPROC_INTERFACE, "socketcan", "udp_multicast"})
# Frames recv() skips after its deadline before giving up (bounds a flood of foreign IDs).
_MAX_SKIP = 256

# Error classes of a SocketCAN error frame (linux/can/error.h), in its can_id.
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004      # controller problem, details in data[1]
CAN_ERR_PROT = 0x008      # protocol violation, data[2] type, data[3] location
CAN_ERR_TRX = 0x010       # transceiver status, data[4]
CAN_ERR_ACK = 0x020       # no acknowledge on transmission
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CNT = 0x200       # TX error counter in data[6], RX in data[7]
# data[1] with CAN_ERR_CRTL.
CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_WARNING = 0x08
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40
_CRTL_PASSIVE = CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE
_CRTL_WARNING = CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING
# Classes counted as bus errors (a streak or rate of them is a fault above).
_BUS_ERROR_CLASSES = CAN_ERR_TX_TIMEOUT | CAN_ERR_PROT | CAN_ERR_ACK | CAN_ERR_BUSERROR
# (attribute, class bit) of the per-class counters.
_ERROR_CLASS_COUNTERS = (
    ("err_tx_timeout", CAN_ERR_TX_TIMEOUT), ("err_lost_arbitration", CAN_ERR_LOSTARB),
    ("err_controller", CAN_ERR_CRTL), ("err_protocol", CAN_ERR_PROT), ("err_transceiver", CAN_ERR_TRX),
    ("err_no_ack", CAN_ERR_ACK), ("err_bus_off", CAN_ERR_BUSOFF), ("err_bus_error", CAN_ERR_BUSERROR),
    ("err_restarted", CAN_ERR_RESTARTED),
)

#: ``CanLink.error_state`` values: the CAN fault-confinement states, in order of severity.
ERROR_ACTIVE, ERROR_WARNING, ERROR_PASSIVE, BUS_OFF = 0, 1, 2, 3
ERROR_STATE_NAMES = ("active", "warning", "passive", "bus_off")


# Strong references on purpose: a link that is dropped without close() stays
# listed (and open) instead of being shut down silently by garbage collection,
# so tests can see the leak.
_live: dict[int, CanLink] = {}


def live_links() -> list[CanLink]:
    """Links opened and not yet closed, oldest first (tests assert this is empty)."""
    return list(_live.values())


def _bus_kwargs(cfg: BusConfig, can_filters: list | None) -> dict[str, Any]:
    kw: dict[str, Any] = {
        "interface": cfg.interface,
        "channel": cfg.channel,
        "ignore_config": True,
        "receive_own_messages": cfg.receive_own_messages,
    }
    if can_filters is not None:
        kw["can_filters"] = can_filters
    if cfg.interface in _IN_PROCESS:
        if cfg.fd:
            kw["protocol"] = can.CanProtocol.CAN_FD
    else:
        kw["fd"] = cfg.fd
    if cfg.interface == "socketcan":
        # python-can's default today, stated so that a change of default cannot
        # silently blind the link to bus-off (it sets CAN_RAW_ERR_FILTER).
        kw["ignore_rx_error_frames"] = False
    if cfg.interface not in _NO_BITRATE:
        kw["bitrate"] = cfg.bitrate
        if cfg.fd and cfg.data_bitrate is not None:
            kw["data_bitrate"] = cfg.data_bitrate
    kw.update(cfg.kwargs)
    return kw


# Interfaces whose python-can filters run in the kernel or the adapter.  Elsewhere
# python-can filters in software inside ``BusABC.recv``, and with timeout 0 a
# frame it filters out makes ``recv`` return None although wanted frames are
# queued behind it: a drain would stop at the first foreign frame (udp_multicast
# echoes every frame we send).  There the link filters by ID itself and keeps
# reading.
KERNEL_FILTERING = frozenset({"socketcan"})


def open_link(
    cfg: BusConfig,
    *,
    rx_ids: Iterable[int] | None = None,
    can_filters: list[dict[str, Any]] | None = None,
    clock_ns: Callable[[], int] = time.monotonic_ns,
) -> CanLink:
    """Open the bus described by ``cfg`` (set-up only; raises :class:`BusOpenError`).

    ``rx_ids``: the only CAN IDs :meth:`CanLink.recv` returns (11-bit data
    frames); on socketcan they also become kernel filters (python-can
    ``can_filters``) unless ``can_filters`` is given explicitly; see
    :data:`KERNEL_FILTERING` for why not elsewhere.  None accepts
    every ID.  ``clock_ns`` stamps receipt (``time.monotonic_ns`` on a real
    loop; lockstep simulation injects its simulated clock).
    """
    ids = None if rx_ids is None else frozenset(int(i) for i in rx_ids)
    if ids is not None:
        bad = [i for i in ids if not 0 <= i <= 0x7FF]
        if bad:
            raise BusOpenError(f"rx_ids {[hex(i) for i in bad]} are not 11-bit IDs")
        if can_filters is None and cfg.interface in KERNEL_FILTERING:
            can_filters = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in sorted(ids)]
    kw = _bus_kwargs(cfg, can_filters)
    try:
        bus = can.Bus(**kw)
    except Exception as exc:  # noqa: BLE001 - set-up: every failure becomes BusOpenError
        raise BusOpenError(
            f"cannot open CAN interface={cfg.interface!r} channel={cfg.channel!r}: "
            f"{type(exc).__name__}: {exc}"
        ) from exc
    return CanLink(bus, cfg, ids, clock_ns)


class CanLink:
    """An open CAN bus speaking ``(can_id, bytes)``; one reader and one writer thread at most.

    Counters, updated in place (the housekeeping thread reads them):
    ``tx_frames``, ``tx_errors`` (failed or timed-out sends), ``rx_frames``
    (returned by ``recv``), ``rx_error_frames`` (CAN error frames, decoded and
    not returned), ``rx_ignored`` (remote, extended or FD frames skipped),
    ``rx_foreign`` (IDs outside ``rx_ids``), ``rx_errors`` (exceptions from the
    backend's receive).  ``last_tx_error`` / ``last_rx_error`` keep the latest
    exception for the housekeeping thread to log.

    Error state, decoded from the error frames ``recv`` reads (plain
    attributes, set on the loop path without allocating):

    - ``error_state``: :data:`ERROR_ACTIVE`, :data:`ERROR_WARNING`,
      :data:`ERROR_PASSIVE` or :data:`BUS_OFF` (names in
      :data:`ERROR_STATE_NAMES`).  A controller-problem frame (``CAN_ERR_CRTL``)
      sets the state its ``data[1]`` reports (passive over warning;
      ``CAN_ERR_CRTL_ACTIVE`` back to active); ``CAN_ERR_BUSOFF`` sets bus-off,
      which only ``CAN_ERR_RESTARTED`` (the controller restarted) or an
      explicit active report leaves.  With ``CAN_ERR_CNT`` the TX/RX error
      counters are kept in ``tx_error_count`` / ``rx_error_count``.
    - ``bus_errors``: error frames carrying a bus error, protocol violation,
      missing ACK or TX timeout (what a rate limit above looks at);
      ``err_*`` count each error class (``err_bus_off``, ``err_no_ack``, ...).

    Nothing here polls ``BusABC.state``: python-can's socketcan never sets it.
    """

    def __init__(self, bus: can.BusABC, cfg: BusConfig, rx_ids: frozenset[int] | None,
                 clock_ns: Callable[[], int] = time.monotonic_ns):
        self.bus = bus
        self._bus_recv = bus.recv  # bound once: recv() is the hottest call of a loop
        self.clock_ns = clock_ns
        self.cfg = cfg
        self.interface = cfg.interface
        self.channel = cfg.channel
        self.rx_ids = rx_ids
        self.send_timeout_s = cfg.send_timeout_s
        self._fd = cfg.fd
        self.closed = False
        self.tx_frames = 0
        self.tx_errors = 0
        self.rx_frames = 0
        self.rx_error_frames = 0
        self.rx_ignored = 0
        self.rx_foreign = 0
        self.rx_errors = 0
        self.error_state = ERROR_ACTIVE  # also sets bus_off and error_passive (plain attributes)
        self.bus_errors = 0
        self.tx_error_count = self.rx_error_count = 0
        for name, _bit in _ERROR_CLASS_COUNTERS:
            setattr(self, name, 0)
        self.last_tx_error: BaseException | None = None
        self.last_rx_error: BaseException | None = None
        # The one Message every send fills in, where the interface copies or
        # serialises it inside send() (1.2 µs of Message.__init__ saved a frame).
        self._tx_msg = (can.Message(is_extended_id=False, is_fd=self._fd, check=False)
                        if cfg.interface in _REUSES_TX_MESSAGE else None)
        # Recorder of every counted frame (drivers.canlog.CanRecorder): None, or an
        # object whose put(t_ns, can_id, data, is_rx) is real-time safe and never raises.
        self.tap = None
        if type(bus) is InProcessBus:
            # Our own interface: its receive queue is read here and frames are handed
            # to it as (can_id, data), one Python call a frame instead of three, and
            # no tuple for a frame that drain() hands on (the lockstep loop moves
            # four frames and polls five empty queues a cycle).  Same counting,
            # skipping and errors as the generic methods, which they fall back to.
            self._rxq = bus._queue
            self._rx_end = bus._rx  # tx_waiting / wake_senders: the senders' side of the queue
            self._spare = bus.spare
            self._bus_send_data = bus.send_data
            self.send = self._send_inproc
            self.recv = self._recv_inproc
            self.drain = self._drain_inproc
        _live[id(self)] = self

    # -- loop path ----------------------------------------------------------------------

    def send(self, can_id: int, data: bytes, timeout_s: float | None = None) -> bool:
        """Send one 11-bit data frame; False (and ``tx_errors += 1``) if it failed or timed out.

        Never blocks longer than ``timeout_s`` (default ``cfg.send_timeout_s``)
        and never raises for bus errors.  Real-time safe: no logging, no
        blocking without a timeout.
        """
        msg = self._tx_msg
        if msg is None:
            msg = can.Message(arbitration_id=can_id, data=data, is_extended_id=False, is_fd=self._fd, check=False)
        else:  # one writer thread, and the interface keeps no reference (_REUSES_TX_MESSAGE)
            msg.arbitration_id = can_id
            msg.data = bytearray(data)
            msg.dlc = len(data)
        try:
            self.bus.send(msg, self.send_timeout_s if timeout_s is None else timeout_s)
        except (can.CanError, OSError) as exc:
            self.tx_errors += 1
            self.last_tx_error = exc
            return False
        self.tx_frames += 1
        if self.tap is not None:
            self.tap.put(self.clock_ns(), can_id, data, False)
        return True

    def _send_inproc(self, can_id: int, data: bytes, timeout_s: float | None = None) -> bool:
        """:meth:`send` on :class:`drivers.inproc.InProcessBus` (``InProcessBus.send_data``)."""
        try:
            self._bus_send_data(can_id, data, self._fd, timeout_s if timeout_s is not None else self.send_timeout_s)
        except (can.CanError, OSError) as exc:
            self.tx_errors += 1
            self.last_tx_error = exc
            return False
        self.tx_frames += 1
        if self.tap is not None:
            self.tap.put(self.clock_ns(), can_id, data, False)
        return True

    def _recv_inproc(self, timeout_s: float) -> tuple[int, bytes, int] | None:
        """:meth:`recv` on :class:`drivers.inproc.InProcessBus`: a queued frame is taken from
        its queue (as ``InProcessBus.recv`` does); waiting and a closed bus go the generic way."""
        q = self._rxq
        bus = self.bus
        if not q or not bus._open:
            if timeout_s <= 0 and bus._open:
                return None
            return CanLink.recv(self, timeout_s)
        msg = q.popleft()  # one reader thread: the queue cannot have emptied since the test
        rx_end = self._rx_end
        if rx_end.tx_waiting:
            rx_end.wake_senders()
        t_rx = self.clock_ns()
        ids = self.rx_ids
        can_id = msg.arbitration_id
        if (msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or (msg.is_fd and not self._fd)
                or (ids is not None and can_id not in ids)):
            return self._recv_skipping(msg, t_rx, t_rx + int(timeout_s * 1e9) if timeout_s > 0 else 0)
        self.rx_frames += 1
        data = bytes(msg.data)
        spare = self._spare
        if len(spare) < 8:
            spare.append(msg)  # nothing else holds it: InProcessBus.send_data may fill it in again
        if self.tap is not None:
            self.tap.put(t_rx, can_id, data, True)
        return can_id, data, t_rx

    def _drain_inproc(self, handler: Callable[[int, bytes, int], Any], max_frames: int) -> int:
        """:meth:`drain` on :class:`drivers.inproc.InProcessBus`: the same frames, handed on
        straight from its queue."""
        q = self._rxq
        bus = self.bus
        if not q or not bus._open:
            if not bus._open:
                CanLink.recv(self, 0.0)  # counts the closed bus as the generic drain does
            return 0
        clock_ns = self.clock_ns
        ids = self.rx_ids
        spare = self._spare
        rx_end = self._rx_end
        n = 0
        while n < max_frames:
            msg = q.popleft()
            if rx_end.tx_waiting:
                rx_end.wake_senders()
            t_rx = clock_ns()
            can_id = msg.arbitration_id
            if (msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or (msg.is_fd and not self._fd)
                    or (ids is not None and can_id not in ids)):
                frame = self._recv_skipping(msg, t_rx, 0)
                if frame is None:
                    return n
                handler(*frame)
            else:
                self.rx_frames += 1
                data = bytes(msg.data)
                if len(spare) < 8:
                    spare.append(msg)  # nothing else holds it: InProcessBus.send_data may fill it in again
                if self.tap is not None:
                    self.tap.put(t_rx, can_id, data, True)
                handler(can_id, data, t_rx)
            n += 1
            if not q or not bus._open:
                if not bus._open and n < max_frames:
                    CanLink.recv(self, 0.0)
                return n
        return n

    def recv(self, timeout_s: float) -> tuple[int, bytes, int] | None:
        """Wait at most ``timeout_s`` for an accepted frame: ``(can_id, data, t_rx_ns)`` or None.

        ``t_rx_ns`` is ``time.monotonic_ns()`` when the frame reached this
        process (``Message.timestamp`` is wall-clock and is not used).  Error
        frames, remote/extended/FD frames and IDs outside ``rx_ids`` are
        skipped and counted; the timeout covers the whole call (frames already
        queued are still looked at after it, at most 256 skipped ones).
        ``timeout_s`` 0 polls; it is required (no "wait forever").  Never raises (backend errors count ``rx_errors`` and return
        None).  Real-time safe: no logging, no blocking beyond the timeout.
        """
        if timeout_s > 0:
            deadline = self.clock_ns() + int(timeout_s * 1e9)
            wait = timeout_s
        else:
            deadline = 0
            wait = 0.0
        try:
            msg = self._bus_recv(wait)
        except (can.CanError, OSError, ValueError) as exc:
            self.rx_errors += 1
            self.last_rx_error = exc
            return None
        if msg is None:
            return None
        t_rx = self.clock_ns()
        # Fast path: the first frame is a wanted one (nearly always, in a loop).
        ids = self.rx_ids
        if (not (msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or (msg.is_fd and not self._fd))
                and (ids is None or msg.arbitration_id in ids)):
            self.rx_frames += 1
            data = bytes(msg.data)
            if self.tap is not None:
                self.tap.put(t_rx, msg.arbitration_id, data, True)
            return msg.arbitration_id, data, t_rx
        return self._recv_skipping(msg, t_rx, deadline)

    def _recv_skipping(self, msg, t_rx: int, deadline: int) -> tuple[int, bytes, int] | None:
        """:meth:`recv` from a frame that may be skipped on: count it, read on until the deadline."""
        bus_recv = self.bus.recv
        ids = self.rx_ids
        mono = self.clock_ns
        skipped = 0
        while True:
            if msg.is_error_frame:
                self._error_frame(msg.arbitration_id, msg.data)
            elif msg.is_remote_frame or msg.is_extended_id or (msg.is_fd and not self._fd):
                self.rx_ignored += 1
            elif ids is not None and msg.arbitration_id not in ids:
                self.rx_foreign += 1
            else:
                self.rx_frames += 1
                data = bytes(msg.data)
                if self.tap is not None:
                    self.tap.put(t_rx, msg.arbitration_id, data, True)
                return msg.arbitration_id, data, t_rx
            skipped += 1
            left = deadline - t_rx
            if left > 0:
                remaining = left * 1e-9
            elif skipped < _MAX_SKIP:
                remaining = 0.0  # past the deadline: only take what is already queued
            else:
                return None
            try:
                msg = bus_recv(remaining)
            except (can.CanError, OSError, ValueError) as exc:
                self.rx_errors += 1
                self.last_rx_error = exc
                return None
            if msg is None:
                return None
            t_rx = mono()

    def _error_frame(self, classes: int, data) -> None:
        """Decode one SocketCAN error frame into the error state. Real-time safe: ints only."""
        self.rx_error_frames += 1
        n = len(data)
        if classes & _BUS_ERROR_CLASSES:
            self.bus_errors += 1
            if classes & CAN_ERR_TX_TIMEOUT:
                self.err_tx_timeout += 1
            if classes & CAN_ERR_PROT:
                self.err_protocol += 1
            if classes & CAN_ERR_ACK:
                self.err_no_ack += 1
            if classes & CAN_ERR_BUSERROR:
                self.err_bus_error += 1
        if classes & CAN_ERR_LOSTARB:
            self.err_lost_arbitration += 1
        if classes & CAN_ERR_TRX:
            self.err_transceiver += 1
        if classes & CAN_ERR_CNT and n >= 8:
            self.tx_error_count = data[6]
            self.rx_error_count = data[7]
        if classes & CAN_ERR_RESTARTED:
            self.err_restarted += 1
            self.error_state = ERROR_ACTIVE
        if classes & CAN_ERR_CRTL:
            self.err_controller += 1
            crtl = data[1] if n >= 2 else 0
            # The frame reports the state the controller is now in (the kernel's
            # can_change_state), so it may also lower the state.
            if crtl & _CRTL_PASSIVE:
                self.error_state = ERROR_PASSIVE
            elif crtl & _CRTL_WARNING:
                self.error_state = ERROR_WARNING
            elif crtl & CAN_ERR_CRTL_ACTIVE:
                self.error_state = ERROR_ACTIVE
        if classes & CAN_ERR_BUSOFF:
            self.err_bus_off += 1
            self.error_state = BUS_OFF

    def drain(self, handler: Callable[[int, bytes, int], Any], max_frames: int) -> int:
        """Hand every frame already waiting (up to ``max_frames``) to ``handler``; never waits.

        Returns the number handled.  Real-time safe if ``handler`` is.
        """
        n = 0
        recv = self.recv
        while n < max_frames:
            frame = recv(0.0)
            if frame is None:
                break
            handler(*frame)
            n += 1
        return n

    # -- housekeeping -------------------------------------------------------------------

    @property
    def state(self) -> str:
        """The decoded error state's name (:data:`ERROR_STATE_NAMES`); cheap, no driver call."""
        return ERROR_STATE_NAMES[self.error_state]

    @property
    def error_state(self) -> int:
        """The decoded fault-confinement state (:data:`ERROR_ACTIVE` .. :data:`BUS_OFF`).

        Setting it (the error-frame decoder does) also sets the plain attributes
        ``bus_off`` (state is bus-off) and ``error_passive`` (error-passive or
        worse), which the supervisor reads every cycle: attribute reads, not
        property calls.
        """
        return self._error_state

    @error_state.setter
    def error_state(self, state: int) -> None:
        self._error_state = state
        self.bus_off = state == BUS_OFF
        self.error_passive = state >= ERROR_PASSIVE

    def stats(self) -> dict[str, int]:
        """A snapshot of the counters (allocates; housekeeping only)."""
        out = {k: getattr(self, k) for k in (
            "tx_frames", "tx_errors", "rx_frames", "rx_error_frames", "rx_ignored", "rx_foreign", "rx_errors",
            "bus_errors", "error_state", "tx_error_count", "rx_error_count")}
        out.update((name, getattr(self, name)) for name, _bit in _ERROR_CLASS_COUNTERS)
        return out

    def close(self) -> None:
        """Shut the bus down (idempotent)."""
        if not self.closed:
            self.closed = True
            _live.pop(id(self), None)
            self.bus.shutdown()

    def __enter__(self) -> CanLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"CanLink(interface={self.interface!r}, channel={self.channel!r}, closed={self.closed})"


# --------------------------------------------------------------------------------------
# Bus load: drivers/busload.py (no python-can there, so `check-config` can check it)

from drivers.busload import bus_load_pct, check_bus_load, frame_bits  # noqa: E402,F401 - re-exported

"""End-to-end protection of CAN payloads: CRC-8 SAE J1850 and an alive counter.

The profile (AUTOSAR E2E Profile 1-like, "variant 1A": data ID in the CRC,
CRC in byte 0, counter in the low nibble of byte 1 in our DBC, although any
byte-aligned 8-bit CRC signal and any counter inside one byte work):

* **CRC**: CRC-8 SAE J1850 — polynomial 0x1D, initial value 0xFF, final XOR
  0xFF, no reflection (check value of ``b"123456789"`` is ``0x4B``) — over the
  16-bit data ID, *low byte first then high byte*, followed by every payload
  byte except the CRC byte, in byte order.  The data ID is per message and
  configured in ``configs/frames.yaml``; it is never sent, so a frame that is
  decoded with another message's layout (a wrong ID, a stale DBC) fails the
  CRC.
* **Alive counter**: for an ``n``-bit counter signal the sender counts
  ``0 .. 2**n - 2`` and wraps (modulo ``2**n - 1``); the all-ones value is
  never sent and is rejected as ``COUNTER_INVALID``.  With the 4-bit counter
  of our DBC that is profile 1's 0..14, 15 invalid.
  :meth:`drivers.layout.FrameCodec.encode` takes any non-negative integer and
  writes it modulo that range, so a sender can pass its free-running cycle
  count.

Checker semantics (:class:`E2EChecker.check`, one checker per received frame):

====================  ========  ================================================
status                accepted  when
====================  ========  ================================================
``OK``                yes       counter advanced by exactly 1
``OK_SOME_LOST``      yes       advanced by 2..``max_delta``; ``delta - 1``
                                added to ``lost``
``OK_SYNC``           yes       first good frame after construction or
                                :meth:`E2EChecker.reset`, or the frame that
                                completes a resynchronisation (below); the
                                counter is adopted, losses are unknown
``WRONG_LENGTH``      no        ``len(data)`` is not the message's DLC
``CRC_ERROR``         no        CRC mismatch (counter not even looked at)
``COUNTER_INVALID``   no        the reserved all-ones counter value
``REPEATED``          no        same counter as the last accepted frame
                                (duplicate or replay)
``COUNTER_JUMP``      no        advanced by more than ``max_delta`` (or went
                                backwards, which modulo arithmetic cannot tell
                                apart)
====================  ========  ================================================

A rejected frame never changes the acceptance state — the last accepted
counter and the receipt time of the last accepted frame — so one corrupt,
replayed or misrouted frame cannot make the next genuine frame look wrong:
after a single ``COUNTER_JUMP`` the next frame carrying the expected counter is
accepted as ``OK``.

**Resynchronisation.**  If the sender really restarted, or more than
``max_delta`` frames were lost, every later frame would be a jump relative to
the frozen state.  Unlike AUTOSAR P1 (which adopts the jumped counter at once)
the checker keeps a separate *candidate* sequence: ``resync_frames``
consecutive CRC-valid frames whose counters each advance by exactly 1 from the
previous rejected frame are needed; the last of them is accepted as
``OK_SYNC`` and becomes the new state (``resyncs`` is counted).  Any accepted
frame clears the candidate.  ``resync_frames = 0`` disables this; then only
:meth:`E2EChecker.reset` (the supervisor's explicit re-arm) re-locks.

**Freshness.**  ``age_ns(now)`` is ``now - t_rx_ns`` of the last *accepted*
frame, where ``t_rx_ns`` is the ``time.monotonic_ns()`` stamp
:meth:`drivers.bus.CanLink.recv` put on it at receipt (not the sender's time
and not ``Message.timestamp``).  Rejected frames do not refresh it.  Before
the first accepted frame the age is :data:`NEVER` and the frame is not fresh.
``is_fresh(now, timeout)`` is ``age <= timeout``; the usual timeout is
:attr:`E2EConfig.stale_periods` frame periods.  ``healthy`` adds the
"invalid after a few bad frames in a row" rule (``consecutive_errors <
max_consecutive_errors``; the emulator's valve uses it).

**Live or backlog.**  A receipt stamp says when a frame reached us, not when
it was sampled: after a stall of the sender (or of a gateway) a queue of old
frames arrives within microseconds, each with a fresh stamp and the next
counter.  So, with a period given (:meth:`E2EChecker.for_codec` does), every
accepted frame is also judged on the spacing of the receipt stamps of its
stream, and ``live`` says whether the last accepted frame belongs to a live
stream:

* a frame accepted after a silence longer than ``stale_periods`` periods, or
  one that completes a resynchronisation, may be the head of a backlog: not
  live (``stalls`` counts the silences).  The first frame after construction
  or :meth:`reset` has nothing to be judged by and is live;
* a frame that completes a run of ``burst_frames`` consecutive frames each
  arriving less than ``burst_fraction`` of a period after the one before is
  part of a burst: not live (``bursts`` counts such frames).  A single short
  spacing is not: a late frame followed by an on-time one is normal jitter;
* after a frame that was not live, the stream stays not live for
  ``settle_periods`` periods of receipt time.

So a sample is fresh only if its counter (accepted), its age and its
stream's timing all say so.

**Foreign senders.**  ``echoes`` counts CRC-valid frames rejected with the
counter of the last accepted frame or one at most ``max_delta`` behind it:
what a second node sending our frame ID (or a replay) produces at its own
rate, while a healthy sender produces one at most after a restart.  The
supervisor turns a rate of them into a fault.
"""
from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field

from drivers import DriverConfigError, LayoutError
from drivers.codegen import run_source

__all__ = [
    "CRC8_TABLE",
    "crc8_j1850",
    "crc8_j1850_update",
    "compile_crc",
    "E2ESpec",
    "E2EConfig",
    "E2EStatus",
    "E2EChecker",
    "is_accepted",
    "NEVER",
    "OK",
    "OK_SOME_LOST",
    "OK_SYNC",
    "WRONG_LENGTH",
    "CRC_ERROR",
    "COUNTER_INVALID",
    "REPEATED",
    "COUNTER_JUMP",
]

_POLY = 0x1D


def _make_table() -> bytes:
    table = bytearray(256)
    for i in range(256):
        crc = i
        for _ in range(8):
            crc = ((crc << 1) ^ _POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table[i] = crc
    return bytes(table)


#: 256-entry lookup table of CRC-8 poly 0x1D (MSB first).
CRC8_TABLE: bytes = _make_table()


def crc8_j1850_update(register: int, data: bytes) -> int:
    """Feed ``data`` into a raw CRC-8/J1850 register (no final XOR): for chaining."""
    t = CRC8_TABLE
    for b in data:
        register = t[register ^ b]
    return register


def crc8_j1850(data: bytes, init: int = 0xFF) -> int:
    """CRC-8 SAE J1850 of ``data``: poly 0x1D, ``init`` (0xFF), final XOR 0xFF.

    ``crc8_j1850(b"123456789") == 0x4B``.
    """
    return crc8_j1850_update(init & 0xFF, data) ^ 0xFF


_position_tables: list[bytes] = []


def _position_table(j: int) -> bytes:
    """``P[b]``: what byte ``b`` adds to the CRC register when ``j`` more bytes follow it.

    The table-driven register update ``r = T[r ^ b]`` is linear over GF(2)
    (``T[x ^ y] == T[x] ^ T[y]``), so after ``n`` bytes the register is
    ``T^n(r0) ^ P_{n-1}[b_1] ^ ... ^ P_0[b_n]`` with ``P_j = T^(j+1)``: one
    independent look-up a byte instead of a chain (two operations fewer a
    byte in CPython).  Built on first use, 256 bytes each.
    """
    while len(_position_tables) <= j:
        prev = _position_tables[-1] if _position_tables else bytes(range(256))
        _position_tables.append(bytes(CRC8_TABLE[x] for x in prev))
    return _position_tables[j]


def crc_source(data_id: int, length: int, crc_index: int, data: str, out: str, indent: str) -> list[str]:
    """Source lines (for generated code) that set ``out`` to the E2E CRC of the bytes in ``data``.

    For code that inlines the CRC (the codecs' ``encode``, the compiled
    :meth:`E2EChecker.check`, :func:`compile_crc`): one expression of
    independent table look-ups (:func:`_position_table`), the data-ID bytes,
    the start value and the final XOR folded into one constant.  The tables
    are the names ``P0``, ``P1``, ...: run the code in a namespace updated
    with :func:`crc_namespace` (after this call).
    """
    start = crc8_j1850_update(0xFF, bytes((data_id & 0xFF, data_id >> 8)))
    body = [i for i in range(length) if i != crc_index]
    n = len(body)
    const = crc8_j1850_update(start, bytes(n)) ^ 0xFF  # T^n(start): every body byte 0
    terms = [str(const)]
    for pos, i in enumerate(body):
        j = n - 1 - pos
        _position_table(j)
        terms.append(f"P{j}[{data}[{i}]]")
    return [f"{indent}{out} = {' ^ '.join(terms)}"]


def crc_defaults(length: int, crc_index: int) -> str:
    """``", P0=P0, P1=P1, ..."``: the tables of :func:`crc_source` as default arguments of a
    generated function (local variables, cheaper to read than globals)."""
    n = length - 1 if 0 <= crc_index < length else length
    return "".join(f", P{j}=P{j}" for j in range(n))


def crc_namespace() -> dict[str, bytes]:
    """The tables :func:`crc_source` code reads, by name."""
    ns: dict[str, bytes] = {"T": CRC8_TABLE}
    ns.update((f"P{j}", t) for j, t in enumerate(_position_tables))
    return ns


def compile_crc(data_id: int, length: int, crc_index: int) -> Callable[[bytes], int]:
    """Build ``f(payload) -> crc`` for one message (done once, at layout load).

    ``f`` computes the E2E CRC described in the module docstring over a
    ``length``-byte payload, skipping byte ``crc_index`` (whatever it holds).
    The data-ID bytes are folded into a constant start register and the byte
    loop is unrolled, so a call costs a few hundred nanoseconds.
    Real-time safe: no logging, no blocking, no allocation beyond ints.
    """
    if not 0 <= data_id <= 0xFFFF:
        raise LayoutError(f"E2E data ID {data_id!r} is not a 16-bit value")
    if not 0 <= crc_index < length <= 64:
        raise LayoutError(f"CRC byte {crc_index} is outside a {length}-byte payload")
    lines = [f"def crc(d{crc_defaults(length, crc_index)}):"] + crc_source(data_id, length, crc_index, "d", "c", "    ")
    lines.append("    return c")
    namespace: dict = crc_namespace()
    run_source("\n".join(lines), f"<e2e crc id=0x{data_id:04x}>", namespace)
    fn = namespace["crc"]
    fn.__doc__ = f"E2E CRC-8/J1850 of a {length}-byte payload, data ID 0x{data_id:04x}, CRC byte {crc_index}."
    return fn


@dataclass(frozen=True)
class E2ESpec:
    """Where the E2E fields of one message live (built by :mod:`drivers.layout`)."""

    name: str
    data_id: int
    length: int          # DLC in bytes
    crc_index: int       # byte index of the 8-bit CRC
    counter_index: int   # byte holding the counter
    counter_shift: int   # bit offset of the counter's LSB inside that byte
    counter_bits: int    # counter width; values 0 .. 2**bits - 2 are sent

    @property
    def counter_modulo(self) -> int:
        return (1 << self.counter_bits) - 1


@dataclass(frozen=True)
class E2EConfig:
    """Receiver-side E2E tuning (one section for every checked frame).

    ``max_delta``: largest accepted counter advance (``delta - 1`` frames are
    counted as lost).  ``resync_frames``: consecutive in-order frames needed to
    re-lock after a jump (0: only an explicit reset re-locks).
    ``stale_periods``: a frame is stale once its age exceeds this many
    nominal periods, and a frame accepted after a longer silence heads a
    possible backlog (module docstring).  ``max_consecutive_errors``:
    rejected frames in a row after which :meth:`E2EChecker.healthy` is False
    even if still fresh (the emulator's valve then fails safe at once).
    ``burst_fraction``, ``burst_frames``, ``settle_periods``: the backlog
    rule of the module docstring.
    """

    max_delta: int = field(default=3, metadata={"range": (1, 7)})
    resync_frames: int = field(default=3, metadata={"range": (0, 14)})
    stale_periods: float = field(default=5.0, metadata={"range": (1.0, 1000.0)})
    max_consecutive_errors: int = field(default=3, metadata={"range": (1, 1000)})
    burst_fraction: float = field(default=0.25, metadata={"range": (0.0, 0.9)})
    burst_frames: int = field(default=2, metadata={"range": (1, 100)})
    settle_periods: float = field(default=2.0, metadata={"range": (0.0, 1000.0)})

    def __post_init__(self) -> None:
        if self.max_delta >= self.stale_periods:
            raise DriverConfigError("stale_periods", f"{self.stale_periods} must exceed max_delta = "
                                    f"{self.max_delta} (lost frames are not a silence)")


class E2EStatus(enum.IntEnum):
    """Result of :meth:`E2EChecker.check`; values ``<= OK_SYNC`` are accepted."""

    OK = 0
    OK_SOME_LOST = 1
    OK_SYNC = 2
    WRONG_LENGTH = 3
    CRC_ERROR = 4
    COUNTER_INVALID = 5
    REPEATED = 6
    COUNTER_JUMP = 7


# Plain-int aliases: what check() returns (cheaper to compare than enum members).
(OK, OK_SOME_LOST, OK_SYNC, WRONG_LENGTH, CRC_ERROR, COUNTER_INVALID, REPEATED,
 COUNTER_JUMP) = (int(s) for s in E2EStatus)

#: ``age_ns`` before any frame was accepted.
NEVER = (1 << 63) - 1


def is_accepted(status: int) -> bool:
    """True for ``OK``, ``OK_SOME_LOST`` and ``OK_SYNC``."""
    return status <= OK_SYNC


class E2EChecker:
    """Receiver state of one protected frame; see the module docstring.

    Counters (updated in place, read by the housekeeping thread):
    ``accepted``, ``lost``, ``crc_errors``, ``counter_errors`` (invalid,
    repeated or jumped), ``length_errors``, ``resyncs``,
    ``consecutive_errors`` (the current streak of rejected frames; reset by
    any accepted frame), ``echoes`` (repeated or older counters), ``stalls``
    and ``bursts`` (accepted frames that were not live, by cause).
    ``last_status`` is the latest result; ``live`` whether the last accepted
    frame came in a live stream (always True without ``period_ns``).
    """

    __slots__ = (
        "spec", "max_delta", "resync_frames", "max_consecutive_errors", "timeout_ns",
        "_crc", "_length", "_crc_index", "_cnt_index", "_cnt_shift", "_cnt_mask",
        "_cnt_modulo", "_synced", "_last_counter", "_t_last_ns", "_cand_counter",
        "_cand_run", "accepted", "lost", "crc_errors", "counter_errors",
        "length_errors", "resyncs", "consecutive_errors", "last_status",
        "period_ns", "burst_gap_ns", "burst_frames", "settle_ns", "_bunched_run", "_live_from_ns",
        "live", "echoes", "stalls", "bursts",
    )

    def __init__(
        self,
        spec: E2ESpec,
        max_delta: int = 3,
        resync_frames: int = 3,
        *,
        timeout_ns: int | None = None,
        max_consecutive_errors: int = 3,
        period_ns: int = 0,
        burst_fraction: float = 0.25,
        burst_frames: int = 2,
        settle_periods: float = 2.0,
    ):
        modulo = spec.counter_modulo
        if not 1 <= max_delta < modulo:
            raise DriverConfigError("max_delta", f"{max_delta} must be in 1..{modulo - 1} for a "
                                    f"{spec.counter_bits}-bit counter ({spec.name})")
        if resync_frames < 0:
            raise DriverConfigError("resync_frames", f"{resync_frames} must be >= 0")
        self.spec = spec
        self.max_delta = max_delta
        self.resync_frames = resync_frames
        self.max_consecutive_errors = max_consecutive_errors
        self.timeout_ns = timeout_ns
        # Live/backlog judgement (module docstring); off with period_ns 0.
        self.period_ns = int(period_ns)
        if self.period_ns and timeout_ns is None:
            raise DriverConfigError("stale_periods", "a period needs a staleness timeout too")
        self.burst_gap_ns = int(burst_fraction * self.period_ns)
        self.burst_frames = max(1, int(burst_frames))
        self.settle_ns = int(settle_periods * self.period_ns)
        self.echoes = 0
        self.stalls = 0
        self.bursts = 0
        self._crc = compile_crc(spec.data_id, spec.length, spec.crc_index)
        self._length = spec.length
        self._crc_index = spec.crc_index
        self._cnt_index = spec.counter_index
        self._cnt_shift = spec.counter_shift
        self._cnt_mask = (1 << spec.counter_bits) - 1
        self._cnt_modulo = modulo
        self.accepted = 0
        self.lost = 0
        self.crc_errors = 0
        self.counter_errors = 0
        self.length_errors = 0
        self.resyncs = 0
        self.consecutive_errors = 0
        self.last_status = -1
        self.reset()
        # The common case of check() compiled for this checker's constants (a
        # subclass with no state of its own; see _compiled_class).
        self.__class__ = _compiled_class(type(self), spec, self.period_ns, self.timeout_ns, self.burst_gap_ns)

    @classmethod
    def for_codec(cls, codec, cfg: E2EConfig | None = None, period_s: float | None = None,
                  max_delta: int | None = None) -> E2EChecker:
        """Checker for a :class:`drivers.layout.FrameCodec` with E2E fields.

        ``period_s`` is the frame's period on this bus (default the layout's
        ``codec.period_s``; nodes pass their loop period); ``timeout_ns`` is
        ``cfg.stale_periods`` of it, and it sets the live/backlog judgement.
        ``max_delta`` overrides ``cfg.max_delta``.
        """
        cfg = E2EConfig() if cfg is None else cfg
        if codec.e2e is None:
            raise LayoutError(f"frame {codec.name!r} has no counter/CRC to check")
        period = codec.period_s if period_s is None else period_s
        period_ns = int(round(period * 1e9)) if period else 0
        timeout_ns = int(round(cfg.stale_periods * period_ns)) if period_ns else None
        return cls(codec.e2e, cfg.max_delta if max_delta is None else max_delta, cfg.resync_frames,
                   timeout_ns=timeout_ns, max_consecutive_errors=cfg.max_consecutive_errors,
                   period_ns=period_ns, burst_fraction=cfg.burst_fraction, burst_frames=cfg.burst_frames,
                   settle_periods=cfg.settle_periods)

    def reset(self) -> None:
        """Forget the sequence: the next good frame is accepted as ``OK_SYNC``.

        Statistics are kept; freshness restarts from :data:`NEVER`.
        """
        self._synced = False
        self._last_counter = -1
        self._t_last_ns = None
        self._cand_counter = -1
        self._cand_run = 0
        self._bunched_run = 0
        self._live_from_ns = 0
        self.live = True

    def _reject(self, status: int) -> int:
        self.consecutive_errors += 1
        self.last_status = status
        return status

    def check(self, data: bytes, t_rx_ns: int) -> int:
        """Check one received payload; return a status (module constants).

        Real-time safe: no logging, no blocking, no allocation beyond ints.
        A rejected frame leaves the acceptance state untouched.
        The live/backlog judgement (module docstring) is inlined: four checks
        a cycle in lockstep, and a method call costs as much as the judgement.
        """
        if len(data) != self._length:
            self.length_errors += 1
            return self._reject(WRONG_LENGTH)
        if self._crc(data) != data[self._crc_index]:
            self.crc_errors += 1
            return self._reject(CRC_ERROR)
        mask = self._cnt_mask
        counter = (data[self._cnt_index] >> self._cnt_shift) & mask
        if counter == mask:
            self.counter_errors += 1
            return self._reject(COUNTER_INVALID)
        if not self._synced:
            status = OK_SYNC
        else:
            delta = (counter - self._last_counter) % self._cnt_modulo
            if delta == 1:
                status = OK
            elif delta == 0:
                self.counter_errors += 1
                self.echoes += 1
                return self._reject(REPEATED)
            elif delta <= self.max_delta:
                self.lost += delta - 1
                status = OK_SOME_LOST
            else:
                self.counter_errors += 1
                if self._cnt_modulo - delta <= self.max_delta:  # at most max_delta behind: old
                    self.echoes += 1
                # Candidate sequence for resynchronisation (not acceptance state).
                if self._cand_run and (counter - self._cand_counter) % self._cnt_modulo == 1:
                    self._cand_run += 1
                else:
                    self._cand_run = 1
                self._cand_counter = counter
                if self.resync_frames and self._cand_run >= self.resync_frames:
                    self.resyncs += 1
                    status = OK_SYNC
                else:
                    return self._reject(COUNTER_JUMP)
        if self.period_ns:
            # Live or backlog, from the receipt spacing (module docstring).
            t_prev = self._t_last_ns
            if t_prev is None:
                # The first frame after start or reset: nothing to judge it by (a
                # backlog shows in the frames that follow it).
                self._bunched_run = 0
                self.live = t_rx_ns >= self._live_from_ns
            elif status == OK_SYNC:
                self._bunched_run = 0
                self._live_from_ns = t_rx_ns + self.settle_ns
                self.live = False
            else:
                dt = t_rx_ns - t_prev
                if dt > self.timeout_ns:
                    self.stalls += 1
                    self._bunched_run = 0
                    self._live_from_ns = t_rx_ns + self.settle_ns
                    self.live = False
                elif dt < self.burst_gap_ns:
                    run = self._bunched_run = self._bunched_run + 1
                    if run >= self.burst_frames:
                        self.bursts += 1
                        self._live_from_ns = t_rx_ns + self.settle_ns
                        self.live = False
                    else:
                        self.live = t_rx_ns >= self._live_from_ns
                else:
                    self._bunched_run = 0
                    self.live = t_rx_ns >= self._live_from_ns
        self._synced = True
        self._last_counter = counter
        self._t_last_ns = t_rx_ns
        self._cand_run = 0
        self.accepted += 1
        self.consecutive_errors = 0
        self.last_status = status
        return status

    @property
    def last_counter(self) -> int:
        """Counter of the last accepted frame (-1 before the first)."""
        return self._last_counter

    @property
    def t_last_ns(self) -> int | None:
        """Receipt stamp of the last accepted frame (None before the first)."""
        return self._t_last_ns

    def age_ns(self, now_ns: int) -> int:
        """``now_ns`` minus the receipt stamp of the last accepted frame, or :data:`NEVER`.

        Real-time safe: no logging, no blocking.
        """
        t = self._t_last_ns
        return NEVER if t is None else now_ns - t

    def is_fresh(self, now_ns: int, timeout_ns: int | None = None) -> bool:
        """True if a frame was accepted no more than ``timeout_ns`` before ``now_ns``.

        ``timeout_ns`` defaults to the checker's ``timeout_ns``.
        Real-time safe: no logging, no blocking.
        """
        t = self._t_last_ns
        if t is None:
            return False
        if timeout_ns is None:
            timeout_ns = self.timeout_ns
            if timeout_ns is None:
                raise ValueError("no timeout_ns given and none configured")
        return now_ns - t <= timeout_ns

    def healthy(self, now_ns: int, timeout_ns: int | None = None) -> bool:
        """Fresh, and fewer than ``max_consecutive_errors`` rejections in a row.

        Real-time safe: no logging, no blocking.
        """
        return self.consecutive_errors < self.max_consecutive_errors and self.is_fresh(now_ns, timeout_ns)

    def stats(self) -> dict[str, int]:
        """A snapshot of the counters (for the housekeeping thread; allocates)."""
        return {
            "accepted": self.accepted,
            "lost": self.lost,
            "crc_errors": self.crc_errors,
            "counter_errors": self.counter_errors,
            "length_errors": self.length_errors,
            "resyncs": self.resyncs,
            "consecutive_errors": self.consecutive_errors,
            "echoes": self.echoes,
            "stalls": self.stalls,
            "bursts": self.bursts,
        }


_compiled: dict[tuple, type] = {}


def _compiled_class(base: type, spec: E2ESpec, period_ns: int, timeout_ns: int | None, burst_gap_ns: int) -> type:
    """A subclass of ``base`` whose ``check`` takes the common case -- right length, CRC good,
    counter advanced by exactly 1, spaced like a live stream -- in straight-line code with the
    frame's constants folded in and the CRC inlined, and hands everything else to
    :meth:`E2EChecker.check`.

    The fast path makes exactly the state changes the generic method makes in
    that case (tests/test_drivers_e2e.py runs every case through it); the
    generic method sees the untouched state otherwise.  The constants are the
    checker's set-up (spec, ``period_ns``, ``timeout_ns``, ``burst_gap_ns``),
    fixed at construction like everything else of a checker but its state.
    """
    key = (base, spec.data_id, spec.length, spec.crc_index, spec.counter_index, spec.counter_shift,
           spec.counter_bits, period_ns, timeout_ns, burst_gap_ns)
    cls = _compiled.get(key)
    if cls is not None:
        return cls
    mask = (1 << spec.counter_bits) - 1
    modulo = mask  # counter values 0 .. 2**bits - 2
    lines = [f"def check(self, data, t_rx_ns, generic=generic{crc_defaults(spec.length, spec.crc_index)}):",
             f"    if len(data) == {spec.length} and self._synced:"]
    lines += crc_source(spec.data_id, spec.length, spec.crc_index, "data", "c", "        ")
    shift = f" >> {spec.counter_shift}" if spec.counter_shift else ""
    lines += [f"        if c == data[{spec.crc_index}]:",
              f"            counter = (data[{spec.counter_index}]{shift}) & {mask}",
              f"            if counter != {mask} and (counter - self._last_counter) % {modulo} == 1:"]
    body = ["self._last_counter = counter", "self._t_last_ns = t_rx_ns", "self._cand_run = 0",
            "self.accepted += 1", "self.consecutive_errors = 0", "self.last_status = 0", "return 0"]
    if period_ns:
        lines += ["                dt = t_rx_ns - self._t_last_ns",
                  f"                if {burst_gap_ns} <= dt <= {timeout_ns}:",
                  "                    self._bunched_run = 0",
                  "                    self.live = t_rx_ns >= self._live_from_ns"]
        lines += [f"                    {b}" for b in body]
    else:
        lines += [f"                {b}" for b in body]
    lines.append("    return generic(self, data, t_rx_ns)")
    ns: dict = crc_namespace()
    ns["generic"] = base.check
    run_source("\n".join(lines), f"<e2e check id=0x{spec.data_id:04x}>", ns)
    check = ns["check"]
    check.__doc__ = E2EChecker.check.__doc__
    cls = type(base.__name__, (base,), {"__slots__": (), "check": check, "__module__": base.__module__,
                                          "__qualname__": base.__qualname__, "_check_source": "\n".join(lines)})
    _compiled[key] = cls
    return cls

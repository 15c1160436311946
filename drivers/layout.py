"""Frame layout: logical frames of the program -> DBC messages, compiled to codecs.

The application speaks only its logical frames and signals, which it passes
to :func:`load_layout` as ``frames`` (name -> signal names, in codec order;
drivers/ knows no rig).  ``configs/frames.yaml`` says which
DBC message and which DBC signals carry them, plus the E2E counter/CRC
signals, data ID and nominal period of each frame; so a rig with other
sensors needs another DBC and another mapping file, not code.  The format is
described at the top of ``configs/frames.yaml``.

:func:`load_layout` reads both files (with :mod:`drivers.dbc`, not cantools),
validates them and compiles every frame into a :class:`FrameCodec` whose
``encode``/``decode`` are specialised Python functions generated once at load
time (like ``dataclasses`` and ``namedtuple`` do): all masks, shifts, scales
and saturation limits are constants, the payload is handled as one integer
(``int.from_bytes``/``to_bytes``) and the CRC loop is unrolled, which keeps a
call around a microsecond in CPython (see ``benchmarks/bench_codec.py``).

Conversions follow the DBC (and cantools): ``raw = round((phys - offset) /
scale)`` (Python's round half to even), ``phys = raw * scale + offset``.
On encode every raw value saturates to the intersection of the signal's bit
width and the DBC ``[min|max]``; a frame in which any value saturated
increments ``codec.saturations``.  Non-finite inputs (NaN, +-inf) take a slow
path: NaN is sent as physical 0 (clamped into range) and +-inf as the range
end; they increment ``codec.nonfinite``.  DBC signals of the message that the
mapping does not use are sent as raw 0.  Both byte orders are supported
(Intel and Motorola); multiplexed and IEEE-float signals, extended IDs and
payloads over 8 bytes are refused with :class:`drivers.LayoutError`.

``frames.yaml`` is read here with ``yaml.safe_load`` because, like the DBC,
it is a description of the bus and not a run setting; the lead's
``load_config`` may instead parse it and pass the mapping (``mapping=``).
"""
from __future__ import annotations

import difflib
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers import DriverConfigError, LayoutError
from drivers.codegen import run_source
from drivers.dbc import Database, Message, Signal, load_dbc
from drivers.e2e import E2ESpec, crc_defaults, crc_namespace, crc_source

__all__ = [
    "DEFAULT_CONFIG_DIR",
    "LayoutConfig",
    "FrameCodec",
    "FrameLayout",
    "load_layout",
]

#: ``configs/`` of the source tree: where relative paths fall back to.
DEFAULT_CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
if not DEFAULT_CONFIG_DIR.is_dir():  # a non-editable install ships them as a package
    try:
        from arcnn_hil_configs import CONFIG_DIR as DEFAULT_CONFIG_DIR  # noqa: F811
    except ImportError:  # pragma: no cover
        pass

_FRAME_KEYS = ("message", "signals", "counter", "crc", "data_id", "period_s")
_TOP_KEYS = ("dbc", "frames")


def _did_you_mean(key: str, known: Sequence[str]) -> str:
    close = difflib.get_close_matches(str(key), list(known), n=1)
    return f"; did you mean {close[0]!r}?" if close else f"; known: {sorted(known)}"


@dataclass(frozen=True)
class LayoutConfig:
    """Config section ``layout``: which mapping and DBC files, optional ID overrides.

    Relative paths resolve against the directory of the config file that
    holds this section (``base_dir`` of :func:`load_layout`), then against
    :data:`DEFAULT_CONFIG_DIR`.  ``dbc_path`` overrides the mapping file's
    ``dbc`` key.  ``can_ids`` maps logical frame names to 11-bit IDs that
    replace the DBC's (``{"valve": 0x202}``).
    """

    frames_path: str = "frames.yaml"
    dbc_path: str | None = None
    can_ids: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        ids: dict[str, int] = {}
        for name, value in dict(self.can_ids).items():
            if isinstance(value, str):
                try:
                    value = int(value, 0)
                except ValueError:
                    raise DriverConfigError(f"can_ids.{name}", f"expected an integer, got {value!r}") from None
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 0x7FF:
                raise DriverConfigError(f"can_ids.{name}", f"{value!r} is not an 11-bit CAN ID [0, 0x7ff]")
            ids[name] = value
        object.__setattr__(self, "can_ids", ids)  # a normalised private copy


def _resolve(path: str | Path, base_dirs: Sequence[Path]) -> Path:
    p = Path(path).expanduser()
    if p.is_absolute():
        return p
    for base in base_dirs:
        candidate = base / p
        if candidate.exists():
            return candidate
    return (base_dirs[0] / p) if base_dirs else p


# --------------------------------------------------------------------------------------
# Bit placement


@dataclass(frozen=True)
class _Placed:
    """A signal's position in the payload integer and its raw limits."""

    sig: Signal
    le: bool            # True: shift applies to int.from_bytes(data, "little")
    shift: int
    mask: int
    raw_lo: int
    raw_hi: int

    @property
    def sign_bit(self) -> int:
        return 1 << (self.sig.length - 1) if self.sig.signed else 0


def _bits(sig: Signal) -> list[int]:
    """Payload bit numbers (byte * 8 + bit-in-byte) a signal occupies."""
    if sig.little_endian:
        return list(range(sig.start, sig.start + sig.length))
    out = []
    j = (sig.start // 8) * 8 + (7 - sig.start % 8)  # big-endian index of the MSB
    for k in range(sig.length):
        jj = j + k
        out.append((jj // 8) * 8 + 7 - jj % 8)
    return out


def _place(msg: Message, sig: Signal) -> _Placed:
    nbits = 8 * msg.dlc
    where = f"{msg.name}.{sig.name}"
    if sig.multiplex:
        raise LayoutError(f"signal {where}: multiplexed signals are not supported")
    if sig.is_float:
        raise LayoutError(f"signal {where}: IEEE float signals are not supported")
    if sig.little_endian:
        shift = sig.start
        if sig.start + sig.length > nbits:
            raise LayoutError(f"signal {where}: bits {sig.start}..{sig.start + sig.length - 1} exceed DLC {msg.dlc}")
    else:
        be_msb = (sig.start // 8) * 8 + (7 - sig.start % 8)
        be_lsb = be_msb + sig.length - 1
        if be_lsb >= nbits:
            raise LayoutError(f"signal {where}: Motorola signal from bit {sig.start} length {sig.length} exceeds DLC {msg.dlc}")
        shift = nbits - 1 - be_lsb
    n = sig.length
    lo, hi = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if sig.signed else (0, (1 << n) - 1)
    if not (sig.minimum == 0 and sig.maximum == 0) and sig.minimum <= sig.maximum:
        a = (sig.minimum - sig.offset) / sig.scale
        b = (sig.maximum - sig.offset) / sig.scale
        a, b = min(a, b), max(a, b)
        lo = max(lo, math.ceil(a - 1e-9))
        hi = min(hi, math.floor(b + 1e-9))
        if lo > hi:
            raise LayoutError(f"signal {where}: [min|max] [{sig.minimum}|{sig.maximum}] holds no raw value")
    return _Placed(sig, sig.little_endian, shift, (1 << n) - 1, lo, hi)


def _r(x: float) -> str:
    return repr(float(x))


# --------------------------------------------------------------------------------------
# Codec


class FrameCodec:
    """A compiled logical frame.

    Attributes: ``name`` (logical), ``message`` (DBC name), ``can_id``,
    ``dlc``, ``signal_names`` (logical, in order), ``dbc_signal_names``,
    ``period_s``, ``data_id`` and ``e2e`` (an :class:`drivers.e2e.E2ESpec`,
    both ``None`` without counter/CRC), ``counter_modulo`` (15 for a 4-bit
    counter; 0 without one), ``signals`` (the DBC :class:`drivers.dbc.Signal`
    of each logical signal), ``saturations`` and ``nonfinite`` (frames
    encoded with a saturated or non-finite value; updated in place).

    ``encode(values, counter=0) -> bytes``
        Physical values in logical order to a ``dlc``-byte payload; writes
        ``counter % counter_modulo`` and the CRC.  Real-time safe: no logging,
        no blocking; allocates only the result (and ints).
    ``decode(data) -> tuple[float, ...]``
        A ``dlc``-byte payload to physical values in logical order (does not
        check length, counter or CRC: that is :class:`drivers.e2e.E2EChecker`'s
        job; shorter data decodes as if zero-padded at the end).  Real-time
        safe: no logging, no blocking; allocates only the tuple.
    """

    def __init__(
        self,
        name: str,
        msg: Message,
        can_id: int,
        signal_map: Mapping[str, str],
        logical: Sequence[str],
        period_s: float,
        counter: str | None = None,
        crc: str | None = None,
        data_id: int | None = None,
    ):
        self.name = name
        self.message = msg.name
        self.can_id = can_id
        self.dlc = msg.dlc
        self.signal_names: tuple[str, ...] = tuple(logical)
        self.dbc_signal_names: tuple[str, ...] = tuple(signal_map[s] for s in logical)
        self.signals: tuple[Signal, ...] = tuple(msg.signals[s] for s in self.dbc_signal_names)
        self.period_s = period_s
        self.saturations = 0
        self.nonfinite = 0
        self._index = {s: i for i, s in enumerate(self.signal_names)}
        self._placed = tuple(_place(msg, s) for s in self.signals)

        self.e2e: E2ESpec | None = None
        self.data_id: int | None = None
        self.counter_modulo = 0
        self._counter: _Placed | None = None
        self._crc_index: int | None = None
        if crc is not None:
            self._setup_e2e(msg, counter, crc, data_id)

        # Overlap check over everything this codec writes.
        used: dict[int, str] = {}
        names = list(self.dbc_signal_names) + [x for x in (counter, crc) if x]
        for sname in names:
            for b in _bits(msg.signals[sname]):
                if b in used:
                    raise LayoutError(f"message {msg.name}: signals {used[b]} and {sname} overlap at bit {b}")
                used[b] = sname

        self._phys_limits = tuple(
            tuple(sorted((p.raw_lo * p.sig.scale + p.sig.offset, p.raw_hi * p.sig.scale + p.sig.offset)))
            for p in self._placed
        )
        self.encode = self._compile_encode()
        self.decode = self._compile_decode()

    def _setup_e2e(self, msg: Message, counter: str | None, crc: str, data_id: int | None) -> None:
        c = msg.signals[crc]
        if c.length != 8 or c.signed or c.scale != 1 or c.offset != 0:
            raise LayoutError(f"CRC signal {msg.name}.{crc} must be an unsigned 8-bit raw signal")
        first = min(_bits(c))
        if first % 8 or sorted(_bits(c)) != list(range(first, first + 8)):
            raise LayoutError(f"CRC signal {msg.name}.{crc} must fill one whole byte")
        if counter is None or data_id is None:
            raise LayoutError(f"frame {self.name!r}: crc needs counter and data_id too")
        k = msg.signals[counter]
        if not 2 <= k.length <= 8 or k.signed or k.scale != 1 or k.offset != 0:
            raise LayoutError(f"counter signal {msg.name}.{counter} must be an unsigned 2..8-bit raw signal")
        kb = _bits(k)
        if len({b // 8 for b in kb}) != 1:
            raise LayoutError(f"counter signal {msg.name}.{counter} must lie inside one byte")
        self._crc_index = first // 8
        # The counter's own placement: full width, no DBC [min|max] clamping (we write c % modulo).
        pk = _place(msg, k)
        self._counter = _Placed(k, pk.le, pk.shift, pk.mask, 0, pk.mask)
        self.counter_modulo = (1 << k.length) - 1
        self.data_id = data_id
        self.e2e = E2ESpec(
            name=self.name, data_id=data_id, length=msg.dlc, crc_index=first // 8,
            counter_index=min(kb) // 8, counter_shift=min(kb) % 8, counter_bits=k.length,
        )

    # -- code generation ------------------------------------------------------------

    def encode_parts(self, out: str = "data") -> tuple[list[str], str, dict[str, Any]]:
        """The generated ``encode`` as parts, for code that inlines it (:class:`runtime.frames.Transmitter`).

        Returns ``(body, defaults, namespace)``: ``body`` is source lines
        (indented 4) that set the variable ``out`` to the payload of the
        physical values in ``values`` with alive counter ``counter`` -- exactly
        what ``encode(values, counter)`` returns, including the slow path and
        the saturation count; ``defaults`` is the extra parameter list
        (``", _codec=_codec, ..."``) the enclosing ``def`` must declare; the
        code runs with ``namespace`` as its globals.
        """
        n = len(self._placed)
        dlc = self.dlc
        vs = [f"v{i}" for i in range(n)]
        defaults = ", _codec=_codec, _slow=_slow"
        defaults += crc_defaults(self.dlc, self.e2e.crc_index) if self.e2e else ""
        lines = [f"    {', '.join(vs)}{',' if n == 1 else ''} = values"]
        lines.append("    try:")
        for i, p in enumerate(self._placed):
            num = f"(v{i} - {_r(p.sig.offset)})" if p.sig.offset else f"v{i}"
            # ``x.__round__()`` is what ``round(x)`` calls (same result, same errors), without
            # the builtin's argument parsing and special-method look-up (~50 ns a value).
            lines.append(f"        r{i} = ({num} / {_r(p.sig.scale)}).__round__()")
        lines.append("    except (ValueError, OverflowError):")
        lines.append(f"        {out} = _slow(values, counter)")
        lines.append("    else:")
        body = ["s = 0"]
        for i, p in enumerate(self._placed):
            body.append(f"if r{i} > {p.raw_hi}:")
            body.append(f"    r{i} = {p.raw_hi}; s = 1")
            body.append(f"elif r{i} < {p.raw_lo}:")
            body.append(f"    r{i} = {p.raw_lo}; s = 1")
        body.append("if s:")
        body.append("    _codec.saturations += 1")
        le_terms, be_terms = [], []
        for i, p in enumerate(self._placed):
            term = f"(r{i} & {hex(p.mask)})" if p.sig.signed else f"r{i}"
            (le_terms if p.le else be_terms).append(f"({term} << {p.shift})" if p.shift else term)
        if self._counter is not None:
            k = self._counter
            term = f"((counter % {self.counter_modulo}) << {k.shift})" if k.shift else f"(counter % {self.counter_modulo})"
            (le_terms if k.le else be_terms).append(term)
        le = " | ".join(le_terms) if le_terms else "0"
        if be_terms:
            be = " | ".join(be_terms)
            body.append(f"a = {le} | int.from_bytes(({be}).to_bytes({dlc}, 'big'), 'little')")
        else:
            body.append(f"a = {le}")
        if self._crc_index is not None:
            # The E2E CRC inlined (drivers.e2e.crc_source): one call fewer a frame.
            sh = f" << {8 * self._crc_index}" if self._crc_index else ""
            body.append(f"d = a.to_bytes({dlc}, 'little')")
            body += crc_source(self.e2e.data_id, dlc, self.e2e.crc_index, "d", "c", "")
            body.append(f"{out} = (a | (c{sh})).to_bytes({dlc}, 'little')")
        else:
            body.append(f"{out} = a.to_bytes({dlc}, 'little')")
        lines += [f"        {b}" for b in body]
        ns: dict[str, Any] = {
            "_codec": self,
            "_slow": self._encode_nonfinite,
        }
        ns.update(crc_namespace())
        return lines, defaults, ns

    def _compile_encode(self):
        body, defaults, ns = self.encode_parts("data")
        lines = [f"def encode(values, counter=0{defaults}):", *body, "    return data"]
        run_source("\n".join(lines), f"<codec {self.name} encode>", ns)
        fn = ns["encode"]
        fn.__doc__ = (f"Encode {self.name} {self.signal_names} -> {self.dlc} bytes (see FrameCodec). "
                      "Real-time safe: no logging, no blocking.")
        self._encode_source = "\n".join(lines)
        return fn

    def _encode_nonfinite(self, values: Sequence[float], counter: int) -> bytes:
        """Slow path when a value is NaN/inf or too large to divide: sanitise, then encode."""
        clean = []
        for v, (lo, hi) in zip(values, self._phys_limits):
            v = float(v)
            if v != v:
                v = min(max(0.0, lo), hi)
            elif v > hi:
                v = hi
            elif v < lo:
                v = lo
            clean.append(v)
        self.nonfinite += 1
        return self.encode(clean, counter)

    def decode_parts(self, targets: Sequence[str], indent: str = "    ") -> tuple[list[str], str]:
        """The generated ``decode`` as parts, for code that inlines it (:mod:`runtime.frames` ports).

        Returns ``(lines, defaults)``: source lines that assign the physical
        values ``decode(data)`` would return, in logical order, to the
        expressions in ``targets`` (names or attributes), reading the payload
        from the variable ``data`` and using the locals ``a`` and ``b``;
        ``defaults`` (``", _fb=int.from_bytes"``) is what the enclosing ``def``
        must declare.
        """
        dlc = self.dlc
        if len(targets) != len(self._placed):
            raise ValueError(f"{self.name}: {len(self._placed)} targets needed, got {len(targets)}")
        lines = []
        if any(p.le for p in self._placed):
            lines.append(f"{indent}a = _fb(data, 'little')")
        if any(not p.le for p in self._placed):
            lines.append(f"{indent}b = _fb(data.ljust({dlc}, b'\\0') if len(data) < {dlc} else data, 'big')")
        outs = []
        for p in self._placed:
            src = "a" if p.le else "b"
            x = f"(({src} >> {p.shift}) & {hex(p.mask)})" if p.shift else f"({src} & {hex(p.mask)})"
            if p.sig.signed:
                sb = hex(p.sign_bit)
                x = f"(({x} ^ {sb}) - {sb})"
            x = f"{x} * {_r(p.sig.scale)}"
            if p.sig.offset:
                x = f"{x} + {_r(p.sig.offset)}"
            outs.append(x)
        if outs:
            lines.append(f"{indent}{', '.join(targets)}{',' if len(outs) == 1 else ''} = "
                         f"{', '.join(outs)}{',' if len(outs) == 1 else ''}")
        return lines, ", _fb=int.from_bytes"

    def _compile_decode(self):
        dlc = self.dlc
        n = len(self._placed)
        names = [f"x{i}" for i in range(n)]
        body, defaults = self.decode_parts(names)
        lines = [f"def decode(data{defaults}):", *body,
                 f"    return ({', '.join(names)}{',' if n == 1 else ''})"]
        ns: dict[str, Any] = {}
        run_source("\n".join(lines), f"<codec {self.name} decode>", ns)
        fn = ns["decode"]
        fn.__doc__ = (f"Decode {dlc} bytes -> {self.name} {self.signal_names} (see FrameCodec). "
                      "Real-time safe: no logging, no blocking.")
        self._decode_source = "\n".join(lines)
        return fn

    # -- helpers (set-up / tooling, not the loop) -------------------------------------

    def index(self, signal: str) -> int:
        """Position of a logical signal in ``encode``/``decode`` tuples."""
        try:
            return self._index[signal]
        except KeyError:
            raise KeyError(f"frame {self.name!r} has no signal {signal!r}"
                           f"{_did_you_mean(signal, self.signal_names)}") from None

    def resolution(self, signal: str) -> float:
        """Physical value of one raw step (the DBC scale)."""
        return abs(self.signals[self.index(signal)].scale)

    def limits(self, signal: str) -> tuple[float, float]:
        """Physical ``(lo, hi)`` that ``encode`` saturates to."""
        return self._phys_limits[self.index(signal)]

    def choices(self, signal: str) -> dict[int, str]:
        """The DBC value table (``VAL_``) of a logical signal, possibly empty."""
        return dict(self.signals[self.index(signal)].choices)

    def decode_counter(self, data: bytes) -> int:
        """The alive counter of a payload (-1 without one)."""
        if self.e2e is None:
            return -1
        e = self.e2e
        return (data[e.counter_index] >> e.counter_shift) & ((1 << e.counter_bits) - 1)

    def __repr__(self) -> str:
        return (f"FrameCodec({self.name!r}, message={self.message!r}, can_id=0x{self.can_id:03x}, "
                f"dlc={self.dlc}, signals={self.signal_names}, period_s={self.period_s})")


# --------------------------------------------------------------------------------------
# Layout


class FrameLayout:
    """All compiled frames of one rig, in the application's frame order.

    ``layout["valve"]`` is a :class:`FrameCodec`; ``layout.by_id(0x201)``
    finds one by CAN ID; iteration yields codecs.
    """

    def __init__(self, codecs: Sequence[FrameCodec], dbc: Database, frames_path: Path | None, dbc_path: Path | None):
        self.frames: dict[str, FrameCodec] = {c.name: c for c in codecs}
        self._by_id: dict[int, FrameCodec] = {c.can_id: c for c in codecs}
        self.dbc = dbc
        self.frames_path = frames_path
        self.dbc_path = dbc_path

    def __getitem__(self, name: str) -> FrameCodec:
        try:
            return self.frames[name]
        except KeyError:
            raise KeyError(f"no frame {name!r}{_did_you_mean(name, list(self.frames))}") from None

    def __iter__(self) -> Iterator[FrameCodec]:
        return iter(self.frames.values())

    def __len__(self) -> int:
        return len(self.frames)

    def __contains__(self, name: object) -> bool:
        return name in self.frames

    def by_id(self, can_id: int) -> FrameCodec | None:
        """The codec for a CAN ID, or None.  Real-time safe: a dict lookup."""
        return self._by_id.get(can_id)

    @property
    def can_ids(self) -> dict[str, int]:
        return {c.name: c.can_id for c in self}

    def ids_of(self, *names: str) -> frozenset[int]:
        """CAN IDs of the named frames (for ``open_link(rx_ids=...)``)."""
        return frozenset(self[n].can_id for n in names)

    def nominal_rates(self) -> dict[str, float]:
        """Frames per second of every frame at its nominal period."""
        return {c.name: 1.0 / c.period_s for c in self}

    def describe(self) -> str:
        """A multi-line summary for the start-up report."""
        lines = [f"layout {self.frames_path} + {self.dbc_path}"]
        for c in self:
            e2e = f" e2e id=0x{c.data_id:04x}" if c.data_id is not None else ""
            lines.append(f"  {c.name:<18} 0x{c.can_id:03x} {c.message:<18} dlc={c.dlc} "
                         f"period={c.period_s * 1e3:g} ms{e2e}")
        return "\n".join(lines)


def _as_int(value: Any, what: str) -> int:
    if isinstance(value, bool):
        raise LayoutError(f"{what}: expected an integer, got {value!r}")
    if isinstance(value, int):
        return value
    if isinstance(value, str):
        try:
            return int(value, 0)
        except ValueError:
            pass
    raise LayoutError(f"{what}: expected an integer, got {value!r}")


def _build(mapping: Mapping[str, Any], dbc: Database, can_ids: Mapping[str, int], src: str,
           logical_frames: Mapping[str, Sequence[str]]) -> list[FrameCodec]:
    if not isinstance(mapping, Mapping):
        raise LayoutError(f"{src}: expected a mapping at the top level")
    for key in mapping:
        if key not in _TOP_KEYS:
            raise LayoutError(f"{src}: {key}: unknown key{_did_you_mean(key, _TOP_KEYS)}")
    frames = mapping.get("frames")
    if not isinstance(frames, Mapping):
        raise LayoutError(f"{src}: frames: expected a mapping of logical frame -> message")
    for name in frames:
        if name not in logical_frames:
            raise LayoutError(f"{src}: frames.{name}: unknown logical frame{_did_you_mean(name, list(logical_frames))}")
    for name in can_ids:
        if name not in logical_frames:
            raise LayoutError(f"layout.can_ids.{name}: unknown frame{_did_you_mean(name, list(logical_frames))}")
    missing = [n for n in logical_frames if n not in frames]
    if missing:
        raise LayoutError(f"{src}: frames: missing logical frames {missing}")

    codecs = []
    for name, logical in logical_frames.items():
        where = f"{src}: frames.{name}"
        entry = frames[name]
        if not isinstance(entry, Mapping):
            raise LayoutError(f"{where}: expected a mapping")
        for key in entry:
            if key not in _FRAME_KEYS:
                raise LayoutError(f"{where}.{key}: unknown key{_did_you_mean(key, _FRAME_KEYS)}")
        msg_name = entry.get("message")
        if msg_name not in dbc.messages:
            raise LayoutError(f"{where}.message: {msg_name!r} is not in {dbc.path}"
                              f"{_did_you_mean(str(msg_name), list(dbc.messages))}")
        msg = dbc.messages[msg_name]
        if msg.is_extended:
            raise LayoutError(f"{where}: message {msg_name} has an extended (29-bit) ID; only 11-bit IDs are supported")
        if not 0 <= msg.dlc <= 8:
            raise LayoutError(f"{where}: message {msg_name} has DLC {msg.dlc}; classic CAN allows 0..8")
        sigmap = entry.get("signals")
        if not isinstance(sigmap, Mapping):
            raise LayoutError(f"{where}.signals: expected a mapping logical signal -> DBC signal")
        for s in sigmap:
            if s not in logical:
                raise LayoutError(f"{where}.signals.{s}: unknown logical signal{_did_you_mean(s, logical)}")
        absent = [s for s in logical if s not in sigmap]
        if absent:
            raise LayoutError(f"{where}.signals: missing logical signals {absent}")
        referenced = [(f"signals.{s}", sigmap[s]) for s in logical]
        counter, crc = entry.get("counter"), entry.get("crc")
        if (counter is None) != (crc is None):
            raise LayoutError(f"{where}: give both counter and crc, or neither")
        if counter is not None:
            referenced += [("counter", counter), ("crc", crc)]
        seen: dict[str, str] = {}
        for key, dbc_sig in referenced:
            if dbc_sig not in msg.signals:
                raise LayoutError(f"{where}.{key}: {dbc_sig!r} is not a signal of {msg_name}"
                                  f"{_did_you_mean(str(dbc_sig), list(msg.signals))}")
            if dbc_sig in seen:
                raise LayoutError(f"{where}.{key}: {dbc_sig} is already used by {seen[dbc_sig]}")
            seen[dbc_sig] = key
        data_id = None
        if crc is not None:
            if "data_id" not in entry:
                raise LayoutError(f"{where}.data_id: required with crc")
            data_id = _as_int(entry["data_id"], f"{where}.data_id")
            if not 0 <= data_id <= 0xFFFF:
                raise LayoutError(f"{where}.data_id: {data_id:#x} is not a 16-bit value")
        elif "data_id" in entry:
            raise LayoutError(f"{where}.data_id: given without counter/crc")
        period = entry.get("period_s")
        if period is None:
            if not msg.cycle_time_ms:
                raise LayoutError(f"{where}.period_s: required (the DBC has no GenMsgCycleTime for {msg_name})")
            period = msg.cycle_time_ms / 1000.0
        try:
            period = float(period)
        except (TypeError, ValueError):
            raise LayoutError(f"{where}.period_s: expected a number, got {period!r}") from None
        if not (math.isfinite(period) and period > 0):
            raise LayoutError(f"{where}.period_s: {period!r} must be > 0")
        can_id = can_ids.get(name, msg.frame_id)
        if not 0 <= can_id <= 0x7FF:
            raise LayoutError(f"{where}: CAN ID {can_id:#x} is not an 11-bit ID")
        try:
            codecs.append(FrameCodec(name, msg, can_id, sigmap, logical, period, counter, crc, data_id))
        except LayoutError as exc:
            raise LayoutError(f"{where}: {exc}") from None

    ids: dict[int, str] = {}
    for c in codecs:
        if c.can_id in ids:
            raise LayoutError(f"{src}: frames {ids[c.can_id]} and {c.name} share CAN ID {c.can_id:#x}")
        ids[c.can_id] = c.name
    return codecs


def load_layout(
    cfg: LayoutConfig | str | Path | None,
    frames: Mapping[str, Sequence[str]],
    *,
    base_dir: str | Path | None = None,
    mapping: Mapping[str, Any] | None = None,
) -> FrameLayout:
    """Read, validate and compile the frame layout (set-up only; raises LayoutError).

    ``cfg`` is a :class:`LayoutConfig`, a path to a mapping file (as
    ``LayoutConfig(frames_path=...)``) or None for the defaults
    (``configs/frames.yaml`` + ``configs/arcnn-hil.dbc``).  ``frames`` is
    the application's logical frames (name -> signal names); the mapping must
    cover exactly these.  ``base_dir`` is
    the directory of the config file the section came from.  ``mapping``
    passes an already-parsed mapping instead of reading ``frames_path``; its
    ``dbc`` is then relative to ``base_dir``.
    """
    if cfg is None:
        cfg = LayoutConfig()
    elif isinstance(cfg, (str, Path)):
        cfg = LayoutConfig(frames_path=str(cfg))
    elif not isinstance(cfg, LayoutConfig):
        raise TypeError(f"load_layout expects a LayoutConfig or a path, got {type(cfg).__name__}")
    bases = [Path(base_dir)] if base_dir is not None else []
    bases.append(DEFAULT_CONFIG_DIR)

    frames_path: Path | None = None
    if mapping is None:
        frames_path = _resolve(cfg.frames_path, bases)
        try:
            import yaml

            with open(frames_path, encoding="utf-8") as fh:
                # libyaml's safe loader when PyYAML has it (every lockstep run loads the
                # layout: the pure-Python parser was 6 of its 10 ms of set-up).
                mapping = yaml.load(fh, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))  # noqa: S506
        except OSError as exc:
            raise LayoutError(f"cannot read frame mapping {frames_path}: {exc}") from exc
        except yaml.YAMLError as exc:
            raise LayoutError(f"{frames_path}: not valid YAML: {exc}") from exc
        if mapping is None:
            raise LayoutError(f"{frames_path}: empty file")
        src = str(frames_path)
        map_bases = [frames_path.parent] + bases
    else:
        src = "layout mapping"
        map_bases = bases
    if not isinstance(mapping, Mapping):
        raise LayoutError(f"{src}: expected a mapping at the top level")

    if cfg.dbc_path is not None:
        dbc_path = _resolve(cfg.dbc_path, bases)
    else:
        if "dbc" not in mapping:
            raise LayoutError(f"{src}: dbc: required (path of the DBC file)")
        dbc_path = _resolve(str(mapping["dbc"]), map_bases)
    dbc = load_dbc(dbc_path)
    codecs = _build(mapping, dbc, cfg.can_ids, src, frames)
    return FrameLayout(codecs, dbc, frames_path, dbc_path)

"""A small reader for the parts of a Vector DBC file that frame codecs need.

Runtime code must not need cantools (a test-only extra), so this module reads:

* ``BO_ <id> <name>: <dlc> <sender>`` — messages; bit 31 of the ID marks an
  extended (29-bit) frame, as in every DBC tool;
* `` SG_ <name> [M|m<k>] : <start>|<length>@<order><sign> (<scale>,<offset>)
  [<min>|<max>] "<unit>" <receivers>`` — signals, Intel (``@1``) and
  Motorola (``@0``) byte order, signed (``-``) or unsigned (``+``);
* ``VAL_ <id> <signal> <n> "<text>" ... ;`` — value tables (enums);
* ``BA_ "GenMsgCycleTime" BO_ <id> <ms>;`` — nominal cycle times;
* ``SIG_VALTYPE_ <id> <signal> : <1|2>;`` — marks IEEE float signals (which
  :mod:`drivers.layout` refuses);
* ``CM_`` comments on messages and signals (kept for tooling, never needed);
* ``VERSION`` and ``BU_`` (node names).

Everything else (``NS_``, ``BS_``, attribute definitions, environment
variables, signal groups, ...) is skipped.  Quoted strings may span lines.
Errors raise :class:`drivers.LayoutError` naming the file and line.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from drivers import LayoutError

__all__ = ["Signal", "Message", "Database", "parse_dbc", "load_dbc"]


@dataclass(frozen=True)
class Signal:
    """One ``SG_`` line.  ``start`` is the DBC start bit (LSB for Intel, MSB for Motorola)."""

    name: str
    start: int
    length: int
    little_endian: bool
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    unit: str = ""
    receivers: tuple[str, ...] = ()
    multiplex: str | None = None          # "M" or "m<k>" when multiplexed
    choices: dict[int, str] = field(default_factory=dict)
    is_float: bool = False
    comment: str | None = None


@dataclass(frozen=True)
class Message:
    """One ``BO_`` block with its signals in file order."""

    name: str
    frame_id: int          # without the extended flag
    is_extended: bool
    dlc: int
    sender: str
    signals: dict[str, Signal]
    cycle_time_ms: int | None = None
    comment: str | None = None


@dataclass(frozen=True)
class Database:
    """What :func:`parse_dbc` found.  ``messages`` keeps file order."""

    messages: dict[str, Message]
    nodes: tuple[str, ...] = ()
    version: str = ""
    path: str | None = None

    def message_by_id(self, frame_id: int) -> Message:
        for m in self.messages.values():
            if m.frame_id == frame_id:
                return m
        raise KeyError(frame_id)


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_BO = re.compile(r"^BO_\s+(\d+)\s+(\w+)\s*:\s*(\d+)\s+(\w+)\s*$")
_SG = re.compile(
    r"^SG_\s+(\w+)\s*(M|m\d+M?)?\s*:\s*(\d+)\s*\|\s*(\d+)\s*@\s*([01])\s*([+-])\s*"
    rf"\(\s*({_NUM})\s*,\s*({_NUM})\s*\)\s*\[\s*({_NUM})\s*\|\s*({_NUM})\s*\]\s*"
    r'"((?:[^"\\]|\\.)*)"\s*(.*)$'
)
_VAL = re.compile(r"^VAL_\s+(\d+)\s+(\w+)\s+(.*?)\s*;\s*$", re.S)
_VAL_PAIR = re.compile(r'(-?\d+)\s+"((?:[^"\\]|\\.)*)"', re.S)
_CYCLE = re.compile(r'^BA_\s+"GenMsgCycleTime"\s+BO_\s+(\d+)\s+(\d+)\s*;\s*$')
_VALTYPE = re.compile(r"^SIG_VALTYPE_\s+(\d+)\s+(\w+)\s*:?\s*([0-3])\s*;\s*$")
_CM_BO = re.compile(r'^CM_\s+BO_\s+(\d+)\s+"((?:[^"\\]|\\.)*)"\s*;\s*$', re.S)
_CM_SG = re.compile(r'^CM_\s+SG_\s+(\d+)\s+(\w+)\s+"((?:[^"\\]|\\.)*)"\s*;\s*$', re.S)
_BARE_NAME = re.compile(r"\w+")
_VERSION = re.compile(r'^VERSION\s+"((?:[^"\\]|\\.)*)"\s*$')


def _count_quotes(s: str) -> int:
    n = 0
    escaped = False
    for ch in s:
        if escaped:
            escaped = False
        elif ch == "\\":
            escaped = True
        elif ch == '"':
            n += 1
    return n


def _statements(text: str, where: str = ""):
    """Yield ``(line_number, statement)``; joins lines while a quote is open, skips ``NS_``."""
    lines = text.splitlines()
    i, n = 0, len(lines)
    while i < n:
        raw = lines[i]
        line = raw.strip()
        lineno = i + 1
        i += 1
        if not line or line.startswith("//"):
            continue
        if line.startswith("NS_") and (line[3:].lstrip().startswith(":") or line == "NS_"):
            # New-symbols list: bare names (usually indented) up to the next statement.
            while i < n and (not lines[i].strip() or _BARE_NAME.fullmatch(lines[i].strip())):
                i += 1
            continue
        stmt = line
        while _count_quotes(stmt) % 2 and i < n:
            stmt += "\n" + lines[i]
            i += 1
        if _count_quotes(stmt) % 2:
            raise LayoutError(f"{where}line {lineno}: unterminated string")
        yield lineno, stmt


def _unescape(s: str) -> str:
    return s.replace('\\"', '"').replace("\\\\", "\\")


def parse_dbc(text: str, path: str | None = None) -> Database:
    """Parse DBC ``text``; ``path`` only names the file in error messages."""
    where = f"{path}: " if path else ""
    raw_msgs: dict[int, dict] = {}     # keyed by the DBC id (with extended flag)
    order: list[int] = []
    nodes: tuple[str, ...] = ()
    version = ""
    current: dict | None = None
    choices: dict[tuple[int, str], dict[int, str]] = {}
    cycles: dict[int, int] = {}
    valtypes: set[tuple[int, str]] = set()
    msg_comments: dict[int, str] = {}
    sig_comments: dict[tuple[int, str], str] = {}

    for lineno, stmt in _statements(text, where):
        keyword = stmt.split(None, 1)[0].rstrip(":")
        try:
            if keyword == "BO_":
                m = _BO.match(stmt)
                if not m:
                    raise LayoutError("malformed BO_ line")
                dbc_id = int(m.group(1))
                if dbc_id in raw_msgs:
                    raise LayoutError(f"duplicate message ID {dbc_id}")
                current = {"id": dbc_id, "name": m.group(2), "dlc": int(m.group(3)),
                           "sender": m.group(4), "signals": [], "line": lineno}
                raw_msgs[dbc_id] = current
                order.append(dbc_id)
            elif keyword == "SG_":
                if current is None:
                    raise LayoutError("SG_ outside a BO_ block")
                m = _SG.match(stmt)
                if not m:
                    raise LayoutError("malformed SG_ line")
                receivers = tuple(r for r in re.split(r"[\s,]+", m.group(12).strip()) if r)
                current["signals"].append(dict(
                    name=m.group(1), multiplex=m.group(2), start=int(m.group(3)),
                    length=int(m.group(4)), little_endian=m.group(5) == "1",
                    signed=m.group(6) == "-", scale=float(m.group(7)), offset=float(m.group(8)),
                    minimum=float(m.group(9)), maximum=float(m.group(10)),
                    unit=_unescape(m.group(11)), receivers=receivers,
                ))
            else:
                current = None
                if keyword == "VAL_":
                    m = _VAL.match(stmt)
                    if not m:
                        raise LayoutError("malformed VAL_ line")
                    pairs = {int(k): _unescape(v) for k, v in _VAL_PAIR.findall(m.group(3))}
                    choices[(int(m.group(1)), m.group(2))] = pairs
                elif keyword == "BA_":
                    m = _CYCLE.match(stmt)
                    if m:
                        cycles[int(m.group(1))] = int(m.group(2))
                elif keyword == "SIG_VALTYPE_":
                    m = _VALTYPE.match(stmt)
                    if not m:
                        raise LayoutError("malformed SIG_VALTYPE_ line")
                    if m.group(3) in ("1", "2"):
                        valtypes.add((int(m.group(1)), m.group(2)))
                elif keyword == "CM_":
                    if m := _CM_BO.match(stmt):
                        msg_comments[int(m.group(1))] = _unescape(m.group(2))
                    elif m := _CM_SG.match(stmt):
                        sig_comments[(int(m.group(1)), m.group(2))] = _unescape(m.group(3))
                elif keyword == "BU_":
                    nodes = tuple(stmt.split(":", 1)[1].split()) if ":" in stmt else ()
                elif keyword == "VERSION":
                    m = _VERSION.match(stmt)
                    version = _unescape(m.group(1)) if m else ""
        except LayoutError as exc:
            raise LayoutError(f"{where}line {lineno}: {exc}") from None

    messages: dict[str, Message] = {}
    for dbc_id in order:
        r = raw_msgs[dbc_id]
        if r["name"] in messages:
            raise LayoutError(f"{where}line {r['line']}: duplicate message name {r['name']!r}")
        signals: dict[str, Signal] = {}
        for s in r["signals"]:
            if s["name"] in signals:
                raise LayoutError(f"{where}message {r['name']}: duplicate signal {s['name']!r}")
            if s["length"] < 1 or s["length"] > 64:
                raise LayoutError(f"{where}signal {r['name']}.{s['name']}: length {s['length']} not in 1..64")
            if s["scale"] == 0:
                raise LayoutError(f"{where}signal {r['name']}.{s['name']}: scale is 0")
            key = (dbc_id, s["name"])
            signals[s["name"]] = Signal(
                **s, choices=choices.get(key, {}), is_float=key in valtypes,
                comment=sig_comments.get(key),
            )
        messages[r["name"]] = Message(
            name=r["name"], frame_id=dbc_id & 0x1FFFFFFF, is_extended=bool(dbc_id & 0x80000000),
            dlc=r["dlc"], sender=r["sender"], signals=signals,
            cycle_time_ms=cycles.get(dbc_id), comment=msg_comments.get(dbc_id),
        )
    return Database(messages=messages, nodes=nodes, version=version, path=path)


def load_dbc(path: str | Path) -> Database:
    """Read and parse a DBC file (DBC files are often cp1252; undecodable bytes are replaced)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise LayoutError(f"cannot read DBC file {path}: {exc}") from exc
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("cp1252", errors="replace")
    return parse_dbc(text, str(path))

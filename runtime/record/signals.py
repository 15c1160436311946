"""Per-cycle signal log (``signals.npy.xz``) and the record's ``summary.json``.

Standard library only (the real-time daemon loads no numpy); the numpy
readers are in :mod:`runtime.record.reader`.

The file
--------
A ``.npy`` file -- one structured array, one named field per column -- held
in concatenated xz streams::

    stream 0   the NPY header, stored (an uncompressed LZMA2 chunk), fixed length
    stream 1   rows 0 .. n1-1          delta filter (distance = row size) + LZMA2
    stream 2   rows n1 .. n2-1
    ...

xz decoders read concatenated streams as one, so any tool sees a plain NPY
file.  Reading it takes one line::

    np.load(lzma.open("signals.npy.xz"))           # structured array; a["position_m"]
    pd.DataFrame(np.load(lzma.open("signals.npy.xz")))
    xz -dc signals.npy.xz > signals.npy            # then np.load("signals.npy")

and :func:`runtime.record.reader.read_signals` gives ``(columns, 2-D float64
array)`` like the ``sim --out`` CSV reader did.

Stream 0 is stored, not compressed, so the row count in its header can be
rewritten in place: after each block is written the header is updated to the
rows written so far.  Stream 0 has check type *none* (no checksum over its
data), so this needs no other change; the row streams carry a CRC32.  The
one-liner therefore reads a file that is still being written, or whose writer
was killed, up to the last block written (numpy stops after the header's row
count, before any torn last stream); :func:`~runtime.record.reader.read_records`
reads every stream
that is complete and passes its CRC -- also rows past the header count -- and
drops a torn (or corrupt) rest.

Size
----
The delta filter subtracts each byte from the same byte of the previous row,
which turns the slowly moving sign/exponent/high-mantissa bytes into zeros;
LZMA2 (preset 1 in normal mode, BT4 match finder, ``nice_len=16``, ``lc=0
lp=4 pb=4``) codes the rest.  Rows are padded to a multiple of
:data:`ROW_ALIGN` (16) bytes with an unnamed void field, which numpy drops
when it reads the header: every field then sits at the same position modulo
16 in every row, and ``lp = pb = 4`` (contexts of position modulo 16) tell
the coder which byte of which field it codes.  Unpadded rows, whose length
is not a multiple of 4, lose that, and compress worse.  What still costs is
noise in the low mantissa bits, which no lossless coder removes -- which is
why the recorder rounds the columns whose low bits are noise
(runtime.node.recorder.KEEP_BITS).  The sizes against the CSV the records
replaced: ``python3 benchmarks/bench_record_loop.py --sizes``
(docs/records.md).  The delta filter takes rows up to 256 bytes (xz's
limit); wider rows are written without it (larger files).

Writing
-------
:class:`SignalWriter` packs each row with one ``struct.pack_into`` into a
preallocated ring (the row layout is the NPY record layout), and a writer
thread compresses what is there every ``flush_interval_s`` (0.5 s) into one
stream, written with one ``os.write`` (lzma releases the GIL while it
compresses).  A full ring drops the row and counts it; nothing blocks the
producer.  Crash safety: after SIGKILL, rows older than ``poll_s +
flush_interval_s`` (0.6 s) plus the compression time are in the file.
Over 10 kills at 1 kHz the newest row read back was at most 0.45 s old
(``read_records``; 0.51 s through ``np.load``).  ``put`` costs 0.47-0.75 µs
for 19 columns, 0.53-0.75 µs for 26; compression 11-18 µs a row, with the
GIL released (benchmarks/bench_record.py).
``fsync`` runs at most every ``fsync_interval_s`` (1 s); after a power loss the
header may count rows the disk does not have -- then ``np.load`` fails and
``read_records`` still reads what is there.

``Summary`` / :func:`write_json_atomic` write ``summary.json`` through a
temporary file and ``os.replace``: a reader never sees half a file.
"""
from __future__ import annotations

import json
import lzma
import math
import os
import struct
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from runtime.record import jsonsafe
from runtime.threads import PollingWriter

__all__ = [
    "SignalWriter",
    "DTYPES",
    "SIGNALS_SUFFIX",
    "Summary",
    "write_json_atomic",
]

SIGNALS_SUFFIX = ".npy.xz"

#: Column types: NPY type code -> (struct code, NPY descr).
DTYPES: dict[str, tuple[str, str]] = {
    "f8": ("d", "<f8"), "f4": ("f", "<f4"),
    "i8": ("q", "<i8"), "i4": ("i", "<i4"), "i2": ("h", "<i2"), "i1": ("b", "|i1"),
    "u8": ("Q", "<u8"), "u4": ("I", "<u4"), "u2": ("H", "<u2"), "u1": ("B", "|u1"),
    "b1": ("?", "|b1"),
}
_ALIASES = {"float64": "f8", "float32": "f4", "int64": "i8", "int32": "i4", "int16": "i2", "int8": "i1",
            "uint64": "u8", "uint32": "u4", "uint16": "u2", "uint8": "u1", "bool": "b1", "?": "b1"}

XZ_MAGIC = b"\xfd7zXZ\x00"
_STREAM_FLAGS = b"\x00\x00"  # check type: none
_NPY_OFFSET = 12 + 12 + 3  # stream header + block header + LZMA2 chunk header
_MAX_HEADER = 10_000  # np.load refuses longer NPY headers by default
_F32_MAX = 3.4028234663852886e38
#: Row size granularity (bytes): LZMA2's largest position context, 2^4 (lp = pb = 4).
ROW_ALIGN = 16


def _crc(data: bytes) -> bytes:
    import zlib

    return struct.pack("<I", zlib.crc32(data))


def _varint(n: int) -> bytes:
    out = bytearray()
    while n >= 0x80:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def _stored_xz(payload: bytes) -> bytes:
    """One xz stream holding ``payload`` uncompressed (LZMA2 chunk type 1), check none.

    The payload sits at byte :data:`_NPY_OFFSET` of the stream and may be
    overwritten in place by bytes of the same length.
    """
    if not 0 < len(payload) <= 65536:
        raise ValueError("stored xz payload must be 1..65536 bytes")
    head = XZ_MAGIC + _STREAM_FLAGS + _crc(_STREAM_FLAGS)
    # block header: size (12 bytes -> 2), flags (1 filter, no sizes), LZMA2 id, 1 property byte
    # (dictionary 4 KiB: nothing is compressed), padding, CRC32
    block_header = bytes([2, 0x00, 0x21, 0x01, 0x00, 0, 0, 0])
    block_header += _crc(block_header)
    data = bytes([0x01]) + struct.pack(">H", len(payload) - 1) + payload + b"\x00"
    unpadded = len(block_header) + len(data)
    block = block_header + data + b"\x00" * (-len(data) % 4)
    index = b"\x00" + _varint(1) + _varint(unpadded) + _varint(len(payload))
    index += b"\x00" * (-len(index) % 4)
    index += _crc(index)
    backward = struct.pack("<I", len(index) // 4 - 1)
    foot = _crc(backward + _STREAM_FLAGS) + backward + _STREAM_FLAGS + b"YZ"
    return head + block + index + foot


def _normalise_dtypes(columns: Sequence[str], dtypes) -> list[str]:
    if dtypes is None:
        dtypes = "f8"
    if isinstance(dtypes, str):
        dtypes = [dtypes] * len(columns)
    elif isinstance(dtypes, Mapping):
        unknown = set(dtypes) - set(columns)
        if unknown:
            raise ValueError(f"signal log: dtypes for unknown columns {sorted(unknown)}")
        dtypes = [dtypes.get(c, "f8") for c in columns]
    dtypes = [_ALIASES.get(str(d), str(d).lstrip("<|=")) for d in dtypes]
    if len(dtypes) != len(columns):
        raise ValueError(f"signal log: {len(columns)} columns but {len(dtypes)} dtypes")
    bad = [d for d in dtypes if d not in DTYPES]
    if bad:
        raise ValueError(f"signal log: dtypes {bad} not in {sorted(DTYPES)}")
    return dtypes


class SignalWriter(PollingWriter):
    """Writes rows of fixed columns to a ``signals.npy.xz`` file from a writer thread.

    ``columns``: field names (unique, non-empty); ``dtypes``: one code of
    :data:`DTYPES` per column, a mapping name -> code (others ``f8``), or one
    code for all.  ``capacity_rows``: ring size, a power of two (default
    32768: 32 s at 1 kHz).

    Loop path: :meth:`put`.  Counters: ``rows_put``, ``rows_written``,
    ``dropped`` (ring full, or after :meth:`close`), ``rejected`` (a row
    struct cannot pack: wrong length, not a number, an int out of range),
    ``clipped`` (rows with a finite value beyond float32 range, stored as
    ±inf).  ``error``: the exception that stopped the writer thread.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        columns: Sequence[str],
        dtypes: Sequence[str] | Mapping[str, str] | str | None = None,
        *,
        capacity_rows: int = 1 << 15,
        flush_interval_s: float = 0.5,
        fsync_interval_s: float = 1.0,
        poll_s: float = 0.1,
        max_block_rows: int = 16384,
        preset: int = 1,
        start: bool = True,
    ):
        columns = [str(c) for c in columns]
        if not columns or any(not c for c in columns) or len(set(columns)) != len(columns):
            raise ValueError(f"signal log: columns must be unique non-empty names, got {columns}")
        self.columns = tuple(columns)
        self.dtypes = tuple(_normalise_dtypes(columns, dtypes))
        if capacity_rows < 2 or capacity_rows & (capacity_rows - 1):
            raise ValueError(f"signal log: capacity_rows {capacity_rows} must be a power of two >= 2")
        if not 0.0 < poll_s <= flush_interval_s <= 10.0 or fsync_interval_s < 0.0:
            raise ValueError("signal log: need 0 < poll_s <= flush_interval_s <= 10 s and fsync_interval_s >= 0")
        self.path = Path(path)
        fmt = "<" + "".join(DTYPES[d][0] for d in self.dtypes)
        self._descr = [(c, DTYPES[d][1]) for c, d in zip(self.columns, self.dtypes)]
        # Rows padded to a multiple of ROW_ALIGN bytes: each field then sits at the same place
        # modulo 16 in every row, which LZMA's position contexts (lp = pb = 4) can use.  NPY
        # stores the pad as an unnamed void field; numpy drops it when it reads the header.
        pad = -struct.calcsize(fmt) % ROW_ALIGN
        if pad:
            fmt += f"{pad}x"
            self._descr.append(("", f"|V{pad}"))
        self._struct = struct.Struct(fmt)
        self.row_bytes = self._struct.size
        self._pack = self._struct.pack_into
        self._f4 = [i for i, d in enumerate(self.dtypes) if d == "f4"]
        self._header_len = self._header_size()
        self._cap = capacity_rows
        self.capacity_rows = capacity_rows
        self._mask = capacity_rows - 1
        self._ring = bytearray(capacity_rows * self.row_bytes)
        for i in range(0, len(self._ring), 4096):  # map every page now, not on the loop's first lap
            self._ring[i] = 0
        self._head = 0
        self._tail = 0
        self.flush_interval_s = flush_interval_s
        self.fsync_interval_s = fsync_interval_s
        self.poll_s = poll_s
        self.max_block_rows = max(1, min(max_block_rows, capacity_rows))
        # Normal mode with a short nice_len: preset 6's ratio at about preset 1's cost (measured).
        # The dictionary need not exceed a block; preset 1's 1 MiB makes each block's compressor
        # allocate ~10 MB, which a daemon under mlockall faults in (and with a low
        # MALLOC_TRIM_THRESHOLD_ gives back) every flush: thousands of missed deadlines (measured).
        dict_size = 4096
        while dict_size < min(self.max_block_rows * self.row_bytes, 1 << 18):
            dict_size <<= 1
        lzma2 = {"id": lzma.FILTER_LZMA2, "preset": preset, "lc": 0, "lp": 4, "pb": 4,
                 "mode": lzma.MODE_NORMAL, "mf": lzma.MF_BT4, "nice_len": 16, "dict_size": dict_size}
        self._filters = ([{"id": lzma.FILTER_DELTA, "dist": self.row_bytes}, lzma2]
                         if self.row_bytes <= 256 else [lzma2])
        self.dropped = 0
        self.rejected = 0
        self.clipped = 0
        self.rows_written = 0
        self.blocks_written = 0
        self.bytes_written = 0
        self.fsyncs = 0
        self.error: BaseException | None = None
        self.closed = False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
        first = _stored_xz(self._npy_header(0))
        self._write(first)
        self._start_writer_thread(f"signals-{self.path.name}", start)

    # -- NPY header ---------------------------------------------------------------------

    def _header_text(self, rows: int) -> str:
        # The row count is right-aligned in a fixed-width field: the header keeps its
        # length whatever the count ("(    123,)" is a valid tuple literal).
        return "{'descr': %r, 'fortran_order': False, 'shape': (%20d,), }" % (self._descr, rows)

    def _header_size(self) -> int:
        n = 10 + len(self._header_text(0).encode("latin1")) + 1
        n += -n % 64
        if n > _MAX_HEADER:
            raise ValueError(f"signal log: {len(self.columns)} columns make a {n}-byte NPY header; "
                             f"np.load refuses more than {_MAX_HEADER}")
        return n

    def _npy_header(self, rows: int) -> bytes:
        body = self._header_text(rows).encode("latin1")
        hl = self._header_len - 10
        body += b" " * (hl - len(body) - 1) + b"\n"
        return b"\x93NUMPY\x01\x00" + struct.pack("<H", hl) + body

    # -- loop path ----------------------------------------------------------------------

    def put(self, row: Sequence) -> bool:
        """Append one row (a tuple of numbers, one per column); False if dropped or rejected.

        Real-time safe: one ``pack_into`` into the preallocated ring, no
        blocking, never raises.  One producer thread only.
        """
        h = self._head
        if h - self._tail >= self._cap:
            self.dropped += 1
            return False
        try:
            self._pack(self._ring, (h & self._mask) * self.row_bytes, *row)
        except (struct.error, TypeError, OverflowError, ValueError):
            return self._put_slow(row, h)
        self._head = h + 1
        return True

    def _put_slow(self, row, h: int) -> bool:
        """A row pack_into refused: finite values beyond float32 range become ±inf."""
        try:
            vals = list(row)
            clipped = False
            for i in self._f4:
                v = vals[i]
                if isinstance(v, (int, float)) and not isinstance(v, bool) and abs(v) > _F32_MAX and math.isfinite(v):
                    vals[i] = math.copysign(math.inf, v)
                    clipped = True
            self._pack(self._ring, (h & self._mask) * self.row_bytes, *vals)
        except (struct.error, TypeError, OverflowError, ValueError, IndexError):
            self.rejected += 1
            return False
        if clipped:
            self.clipped += 1
        self._head = h + 1
        return True

    @property
    def rows_put(self) -> int:
        return self._head

    # -- writer thread ------------------------------------------------------------------

    def _write(self, data) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
            self.bytes_written += n

    def _write_pending(self) -> int:
        """Compress the rows in the ring into streams of at most ``max_block_rows``; returns rows."""
        done = 0
        rs, cap = self.row_bytes, self._cap
        ring = memoryview(self._ring)
        while True:
            t = self._tail
            n = min(self._head - t, self.max_block_rows)
            if n <= 0:
                break
            comp = lzma.LZMACompressor(format=lzma.FORMAT_XZ, check=lzma.CHECK_CRC32, filters=self._filters)
            start = t & self._mask
            first = min(n, cap - start)
            parts = [comp.compress(ring[start * rs:(start + first) * rs])]
            if first < n:
                parts.append(comp.compress(ring[0:(n - first) * rs]))
            parts.append(comp.flush())
            self._write(b"".join(parts))
            self._tail = t + n  # the slots are free once compressed and written
            self.rows_written += n
            self.blocks_written += 1
            done += n
        if done:
            os.pwrite(self._fd, self._npy_header(self.rows_written), _NPY_OFFSET)
        return done

    WHAT = "signal log"

    def _write_due(self) -> bool:
        return self._head - self._tail >= self.max_block_rows

    def _write_out(self, fsync: bool) -> None:
        self._write_pending()
        if fsync:
            os.fsync(self._fd)
            self.fsyncs += 1

    def close(self, timeout_s: float = 10.0) -> dict:
        """Write every row still in the ring, fsync, close; returns :meth:`stats`. Idempotent."""
        if self.closed:
            return self.stats()
        self.closed = True
        if not self._stop_writer_thread(timeout_s):
            return self.stats()
        try:
            if self.error is None:
                self._write_pending()
            os.fsync(self._fd)
            self.fsyncs += 1
        except OSError as exc:
            self.error = self.error or exc
        finally:
            os.close(self._fd)
        self._cap = -1
        return self.stats()

    def stats(self) -> dict:
        return {
            "path": str(self.path),
            "columns": len(self.columns),
            "row_bytes": self.row_bytes,
            "rows_put": self._head,
            "rows_written": self.rows_written,
            "dropped": self.dropped,
            "rejected": self.rejected,
            "clipped": self.clipped,
            "backlog": max(0, self._head - self._tail),
            "blocks_written": self.blocks_written,
            "bytes_written": self.bytes_written,
            "fsyncs": self.fsyncs,
            "error": None if self.error is None else repr(self.error),
        }

    def __enter__(self) -> SignalWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------
# summary.json


def _json_default(obj: Any):
    if hasattr(obj, "item"):  # numpy scalars
        return obj.item()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def write_json_atomic(path: str | os.PathLike, obj: Any, *, indent: int | None = 2) -> Path:
    """Write ``obj`` as JSON to ``path`` via a temporary file, fsync and ``os.replace``.

    Valid JSON: a non-finite float is written as ``null`` (:mod:`runtime.record.jsonsafe`;
    records before it hold the tokens ``NaN`` / ``Infinity``, which ``json.loads`` reads).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            jsonsafe.dump(obj, fh, indent=indent, default=_json_default)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    try:  # the rename itself survives a power loss once the directory is synced
        dfd = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
    return path


class Summary:
    """A ``summary.json`` kept as a dict and rewritten atomically on :meth:`write`.

    ``update()`` merges keys (nested dicts are merged one level deep, so two
    writers of different sub-keys of ``"record"`` do not erase each other).
    """

    def __init__(self, path: str | os.PathLike, initial: Mapping[str, Any] | None = None):
        self.path = Path(path)
        self.data: dict[str, Any] = dict(initial or {})

    def update(self, mapping: Mapping[str, Any] | None = None, /, **kv: Any) -> Summary:
        for key, value in {**(mapping or {}), **kv}.items():
            old = self.data.get(key)
            if isinstance(old, dict) and isinstance(value, Mapping):
                self.data[key] = {**old, **value}
            else:
                self.data[key] = value
        return self

    def write(self, mapping: Mapping[str, Any] | None = None, /, **kv: Any) -> Path:
        if mapping or kv:
            self.update(mapping, **kv)
        return write_json_atomic(self.path, self.data)

    @staticmethod
    def read(path: str | os.PathLike) -> dict:
        return json.loads(Path(path).read_text(encoding="utf-8"))

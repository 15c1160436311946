"""CAN log of a run: a non-blocking tap on :class:`~drivers.bus.CanLink`, written by python-can.

Loop path
---------
``link.tap = recorder`` makes :meth:`CanLink.send` (after a successful send)
and :meth:`CanLink.recv` (for every frame it returns, i.e. exactly the frames
``tx_frames`` / ``rx_frames`` count) call::

    recorder.put(t_ns, can_id, data, is_rx)

:meth:`CanRecorder.put` packs the frame into a preallocated ring of
fixed-size records (``struct.pack_into``: sequence number, stamp, ID, length,
flags, 8 or 64 data bytes) and returns.  It never blocks, never raises, creates
no ``can.Message``, no bytes and no container; the only objects the interpreter
makes are the ints of the arithmetic (pymalloc, no Python-level allocation we
could avoid).  A full ring drops the frame and counts it (``dropped``): never
silent, :meth:`CanRecorder.stats` and the summary/journal read it.

``CanLink`` allows one reader thread and one writer thread, so the ring has up
to two producers.  A slot is claimed with ``next(itertools.count())`` (one C
call, atomic under the GIL) and written with one ``pack_into`` (also one C
call), so two producers never share a slot; the capacity test uses a hint that
a racing producer can make stale by one, and a slot overwritten that way is
detected by its sequence number and counted (``overwritten``), not written
twice.  (Free-threaded CPython is not supported: it needs a lock here.)

Writer thread
-------------
Every ``poll_s`` (0.1 s) the thread turns the frames in the ring into
``can.Message`` s and hands them to python-can's writer for the file's
extension: ``.blf`` (default, :class:`can.BLFWriter`), ``.asc``
(:class:`can.ASCWriter`), ``.log`` (candump ``-L``, :class:`can.CanutilsLogWriter`)
and ``.csv`` (:class:`can.CSVWriter`) -- the same classes ``can.Logger(path)``
picks by extension (``can.io.logger.MESSAGE_WRITERS``).  ``can.Logger`` itself
is not called because it opens the file with the default 8 KiB buffer, which
lets the OS see a message cut in half whenever the buffer fills; here the file
is opened with a buffer larger than a flush's worth of frames, so what reaches
the kernel is whole messages (whole BLF containers, whole lines), written at
the flush points only.  Every ``flush_interval_s`` (0.5 s) the thread pushes
the file to the kernel and, at most every ``fsync_interval_s`` (1 s), fsyncs it.

Timestamps
----------
Frames carry the link's receipt (or send) stamp, ``CLOCK_MONOTONIC`` on a real
loop.  The log holds wall-clock epoch seconds: ``(t_ns + offset) * 1e-9`` with
``offset = time.time_ns() - clock_ns()`` taken once, when the recorder is
made (the tightest of a few brackets).  A wall-clock step during the run does
not move the stamps (they stay monotonic); the offset is in :meth:`stats` for
the record.  Lockstep links run on a simulated clock: :meth:`CanRecorder.for_link`
takes the offset against the link's own clock, so simulated t = 0 maps to
the wall time the recorder was made.  A float epoch time resolves about
0.24 µs, which BLF and candump keep to the µs, CSV in full, and ASC to the µs
(see ``_AscWriter``).

What each format keeps
----------------------
==========  ===========  =============  =======================================
format      direction    channel        notes
==========  ===========  =============  =======================================
``.blf``    Tx/Rx        number         digits at the end of the link's channel
                                        name (``arcnn0`` -> 0); Vector tools
``.asc``    Tx/Rx        number         as BLF; read back with
                                        ``relative_timestamp=False`` for epoch
                                        times (python-can defaults to relative);
                                        the start is a local-time date line, so
                                        read in another time zone the epoch
                                        times shift by the difference
``.log``    T/R          name           candump ``-L``; can-utils read it
``.csv``    --           --             python-can's CSV: no channel, no
                                        direction (read back as Rx)
==========  ===========  =============  =======================================

Cost (benchmarks/bench_record.py, 2-core VM shared with other jobs)
-------------------------------------------------------------------
``put`` 0.32 µs; a virtual-bus send + recv with a tap on both links 0.8 µs
more than without (8.9 -> 9.7 µs).  The writer thread holds the GIL for
2.7-6 µs a frame (BLF 3.2-6.0, ASC 3.9-6.0, candump/CSV 2.7-3.9, over two
runs): at 4000 frames/s that is 1-2.4 % of a core the loop thread may wait
for, each wait bounded by the switch interval the RT set-up sets (200 µs).

Crash safety (SIGKILL; tested by ``tests/test_canlog.py``)
----------------------------------------------------------
Everything the writer thread flushed is in the kernel and survives the
process: frames older than ``poll_s + flush_interval_s`` (0.6 s) read back;
over 10 kills at 1 kHz the newest surviving frame was at most 0.47 s old
(median 0.17 s), in every format.
BLF is compressed in containers and python-can's ``BLFWriter`` buffers up to
128 KiB before writing one and writes its header (start time, object count,
file size) only at ``stop()``; :class:`_BlfWriter` closes a container at every
flush and rewrites the header in place then, so a killed BLF file is a
complete BLF file as of its last flush (Vector tools included).  Text formats
are cut at a line boundary for the same reason (the large buffer).  Should
the kernel be interrupted inside a flush's single ``write`` (a partial
write), :func:`read_frames` drops the torn tail; ``can.LogReader`` would then
raise at the end (BLF: ``struct.error``) or, for a text format, may misparse
the last line.
"""
from __future__ import annotations

import datetime
import io
import itertools
import math
import os
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import can

from runtime.threads import PollingWriter

__all__ = [
    "FORMATS",
    "DEFAULT_FORMAT",
    "CanRecorder",
    "Frame",
    "CanLog",
    "read_frames",
    "measure_epoch_offset_ns",
]

#: Extensions the recorder writes (python-can's writer classes for them).
FORMATS = (".blf", ".asc", ".log", ".csv")
DEFAULT_FORMAT = ".blf"

_FLAG_RX = 1
_FLAG_VOID = 0x80  # put() could not pack the frame
# The kernel must see whole messages only: the file buffer holds several flushes' worth.
_FILE_BUFFER = 4 << 20


def _prefault(buf: bytearray) -> None:
    """Touch every page now: a large bytearray is mapped lazily, and the first lap of the
    ring would take a page fault per 4 KiB on the loop path (without mlockall)."""
    for i in range(0, len(buf), 4096):
        buf[i] = 0


def measure_epoch_offset_ns(clock_ns: Callable[[], int] = time.monotonic_ns, samples: int = 7) -> int:
    """``time.time_ns() - clock_ns()``, from the tightest of ``samples`` brackets."""
    best = None
    for _ in range(samples):
        a = clock_ns()
        wall = time.time_ns()
        b = clock_ns()
        if best is None or b - a < best[0]:
            best = (b - a, wall - (a + b) // 2)
    return best[1]


class _BlfWriter(can.BLFWriter):
    """BLFWriter whose file is a complete BLF file after every :meth:`checkpoint`.

    Uses two private methods of python-can's BLFWriter (``_flush``: write the
    buffered objects as a container; ``_write_header``) -- present from 3.x to
    4.6; the round-trip and SIGKILL tests fail if they change.
    """

    _checkpointed_objects = -1

    def checkpoint(self) -> None:
        if self.object_count == self._checkpointed_objects:
            self.file.flush()
            return
        while self._buffer_size > 0:
            self._flush()
        end = self.file.tell()
        self.file.seek(0)
        self._write_header(end)
        self.file.seek(end)
        self.file.flush()
        self._checkpointed_objects = self.object_count


class _AscWriter(can.ASCWriter):
    """ASCWriter whose header ``date`` is the measurement start.

    python-can writes ``date`` as the time the writer was made and the frame
    times relative to the first event, and its reader adds the two: absolute
    times come back off by the gap.  Here the ``date`` line is ``start_s``
    (a whole millisecond, the resolution of that line) and the first event is
    logged at ``start_s``, so ``relative_timestamp=False`` reads back epoch
    times to the µs.  Overrides the private ``_format_header_datetime``: its
    first call formats ``start_s``, and every call pads the milliseconds.
    """

    def __init__(self, file: Any, start_s: float, **kwargs: Any):
        self._date_s: float | None = start_s
        super().__init__(file, **kwargs)
        self.log_event("arcnn-hil CAN log", start_s)

    def _format_header_datetime(self, dt: datetime.datetime) -> str:
        if self._date_s is not None:
            dt = datetime.datetime.fromtimestamp(self._date_s)
            self._date_s = None
        # python-can 4.6 writes the milliseconds unpadded ("12:00:00.43" for 43 ms), which its
        # reader (and Vector's) takes for 430 ms: zero-padded here.
        return dt.strftime(f"%a %b %d %H:%M:%S.{dt.microsecond // 1000:03d} %Y")


class CanRecorder(PollingWriter):
    """A bounded, non-blocking CAN frame recorder with a writer thread (see the module doc).

    ``path``: the log file; its extension picks the format (:data:`FORMATS`).
    ``channel``: the channel name written with every frame (the link's).
    ``fd``: frames are CAN FD (64-byte slots instead of 8).
    ``capacity``: ring slots, a power of two (default 16384: 4 s at 4000 frames/s).
    ``clock_ns`` / ``epoch_offset_ns``: the clock the stamps come from, and
    the offset to epoch time (default: measured now against ``clock_ns``).

    Counters (read at any time, e.g. by housekeeping): ``dropped`` (ring full),
    ``overwritten`` (a racing second producer), ``truncated`` (data longer
    than the slot, cut), ``frames_written``; :meth:`stats` gives all.
    ``error`` holds the exception that stopped the writer thread, if any
    (:meth:`check` re-raises it); frames put after that are dropped and counted.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        channel: str = "can0",
        fd: bool = False,
        capacity: int = 1 << 14,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        epoch_offset_ns: int | None = None,
        flush_interval_s: float = 0.5,
        fsync_interval_s: float = 1.0,
        poll_s: float = 0.1,
        start: bool = True,
    ):
        self.path = Path(path)
        self.format = self.path.suffix.lower()
        if self.format not in FORMATS:
            raise ValueError(f"CAN log {self.path}: extension {self.path.suffix!r} is not one of {list(FORMATS)}")
        if capacity < 2 or capacity & (capacity - 1):
            raise ValueError(f"CAN log capacity {capacity} must be a power of two >= 2")
        if not 0.0 < flush_interval_s <= 10.0 or not 0.0 <= fsync_interval_s <= 3600.0 or not 0.0 < poll_s <= flush_interval_s:
            raise ValueError("CAN log: need 0 < poll_s <= flush_interval_s <= 10 s and 0 <= fsync_interval_s")
        self.channel = str(channel).replace(" ", "_") or "can0"
        # BLF and ASC store a channel number: converted once here, not per message by python-can
        self._msg_channel = (can.util.channel2int(self.channel) if self.format in (".blf", ".asc")
                             else self.channel)
        self.fd = bool(fd)
        self.slot_bytes = 64 if fd else 8
        self.capacity = capacity
        self.clock_ns = clock_ns
        self.epoch_offset_ns = epoch_offset_ns if epoch_offset_ns is not None else measure_epoch_offset_ns(clock_ns)
        self.flush_interval_s = flush_interval_s
        self.fsync_interval_s = fsync_interval_s
        self.poll_s = poll_s
        # Record: sequence+1 (0 = never written), t_ns, can_id, length, flags, data.
        self._rec = struct.Struct(f"<qqIBB{self.slot_bytes}s")
        self._rs = self._rec.size
        self._pack = self._rec.pack_into
        self._ring = bytearray(capacity * self._rs)
        _prefault(self._ring)
        self._mask = capacity - 1
        self._cap = capacity
        self._seq = itertools.count(1)
        self._head = 0  # hint: frames claimed (exact with one producer)
        self._tail = 0  # frames the writer has taken
        # counters
        self.dropped = 0
        self.overwritten = 0
        self.truncated = 0
        self.rejected = 0
        self.frames_written = 0
        self.flushes = 0
        self.fsyncs = 0
        self.error: BaseException | None = None
        self.closed = False
        # file: opened now, so a bad path fails at set-up
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.format == ".blf":
            self._fh: Any = open(self.path, "wb", buffering=_FILE_BUFFER)  # noqa: SIM115 - closed by the writer
        else:
            self._fh = open(self.path, "w", encoding="ascii", newline="\n", buffering=_FILE_BUFFER)  # noqa: SIM115
        self._writer: can.io.generic.MessageWriter | None = None
        self._link = None
        self._start_writer_thread(f"canlog-{self.path.name}", start)

    @classmethod
    def for_link(cls, link, path: str | os.PathLike, **kwargs: Any) -> CanRecorder:
        """A recorder for ``link`` (its channel, FD mode and clock), attached as its tap."""
        kwargs.setdefault("channel", link.channel)
        kwargs.setdefault("fd", link.cfg.fd)
        kwargs.setdefault("clock_ns", link.clock_ns)
        rec = cls(path, **kwargs)
        rec.attach(link)
        return rec

    def attach(self, link) -> None:
        link.tap = self
        self._link = link

    def detach(self) -> None:
        if self._link is not None and getattr(self._link, "tap", None) is self:
            self._link.tap = None
        self._link = None

    # -- loop path ----------------------------------------------------------------------

    def put(self, t_ns: int, can_id: int, data: bytes, is_rx: bool) -> None:
        """Record one frame. Real-time safe: never blocks, never raises, no Python objects made."""
        if self._head - self._tail >= self._cap:
            self.dropped += 1
            return
        h = next(self._seq)
        off = ((h - 1) & self._mask) * self._rs
        try:
            self._pack(self._ring, off, h, t_ns, can_id, len(data), is_rx, data)
        except (struct.error, TypeError, OverflowError):
            # a frame the record cannot hold (ID or stamp out of range, data not
            # bytes): the slot is marked void, so the writer skips and counts it
            self._pack(self._ring, off, h, 0, 0, 0, _FLAG_VOID, b"")
        self._head = h

    # -- writer thread ------------------------------------------------------------------

    def _start_writer(self, first_ts: float) -> None:
        fh = self._fh
        if self.format == ".blf":
            self._writer = _BlfWriter(fh, channel=1)
        elif self.format == ".asc":
            self._writer = _AscWriter(fh, math.floor(first_ts * 1000.0) / 1000.0)
        elif self.format == ".log":
            self._writer = can.CanutilsLogWriter(fh, channel=self.channel)
        else:
            self._writer = can.CSVWriter(fh)

    def _drain(self, chunk: int = 512) -> None:
        """Hand every frame in the ring to the python-can writer, ``chunk`` at a time."""
        unpack = self._rec.unpack_from
        ring, mask, rs = self._ring, self._mask, self._rs
        off = self.epoch_offset_ns
        fd, slot, channel = self.fd, self.slot_bytes, self._msg_channel
        Message = can.Message
        while True:
            e = self._tail
            n = 0
            while n < chunk:
                seq, t_ns, can_id, length, flags, data = unpack(ring, (e & mask) * rs)
                if seq <= e:
                    break  # not written yet: the slot still holds the previous lap
                e += 1
                if seq > e:
                    self.overwritten += 1  # lapped by a racing second producer
                    continue
                if flags & _FLAG_VOID:
                    self.rejected += 1
                    continue
                if length > slot:
                    self.truncated += 1
                    length = slot
                ts = (t_ns + off) * 1e-9
                if self._writer is None:
                    self._start_writer(ts)
                self._writer.on_message_received(Message(
                    timestamp=ts, arbitration_id=can_id, is_extended_id=can_id > 0x7FF,
                    is_rx=bool(flags & _FLAG_RX), is_fd=fd, dlc=length, data=data[:length],
                    channel=channel, check=False))
                n += 1
            self.frames_written += n
            self._tail = e
            if n < chunk:
                return
            time.sleep(0)  # let the loop thread have the GIL between chunks

    def _flush_file(self, fsync: bool) -> None:
        w = self._writer
        if isinstance(w, _BlfWriter):
            w.checkpoint()
        else:
            self._fh.flush()
        if fsync:
            os.fsync(self._fh.fileno())
            self.fsyncs += 1
        self.flushes += 1

    WHAT = "CAN log"

    def _on_wake(self) -> None:
        self._drain()

    def _write_out(self, fsync: bool) -> None:
        self._flush_file(fsync)

    def close(self, timeout_s: float = 10.0) -> dict:
        """Detach, write everything still in the ring, finish the file; returns :meth:`stats`."""
        if self.closed:
            return self.stats()
        self.detach()
        self.closed = True
        if self._thread.is_alive():
            if not self._stop_writer_thread(timeout_s):
                return self.stats()  # it owns the file; leave it be
        elif self.error is None:
            self._drain()  # never started
        try:
            if self._writer is None:
                self._start_writer(time.time())
            if isinstance(self._writer, _BlfWriter):
                self._writer.checkpoint()
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._writer.stop()  # BLF: final header; ASC: end marker; closes the file
        except Exception as exc:  # noqa: BLE001 - reported in stats()/check(), like the thread's
            if self.error is None:
                self.error = exc
        finally:
            if not self._fh.closed:
                try:
                    self._fh.close()  # flushes what is buffered: ENOSPC on a full disk
                except OSError as exc:
                    if self.error is None:
                        self.error = exc
        self._cap = -1
        return self.stats()

    def stats(self) -> dict:
        """Counters and file state (allocates; housekeeping only)."""
        return {
            "path": str(self.path),
            "format": self.format.lstrip("."),
            "frames_put": self._head,
            "frames_written": self.frames_written,
            "dropped": self.dropped,
            "overwritten": self.overwritten,
            "truncated": self.truncated,
            "rejected": self.rejected,
            "backlog": max(0, self._head - self._tail),
            "flushes": self.flushes,
            "fsyncs": self.fsyncs,
            "epoch_offset_ns": self.epoch_offset_ns,
            "error": None if self.error is None else repr(self.error),
        }

    def __enter__(self) -> CanRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------
# Reading back


class Frame(NamedTuple):
    """One logged frame, python-can-free for the layers above ``drivers/``."""

    timestamp: float  # epoch seconds
    can_id: int
    data: bytes
    is_rx: bool
    channel: int | str | None
    is_fd: bool


class CanLog(NamedTuple):
    frames: list[Frame]
    torn: bool  # the file ended inside a message (killed writer); those bytes were dropped
    error: str | None  # what the python-can reader raised at the torn tail


def read_frames(path: str | os.PathLike) -> CanLog:
    """Every complete frame of a CAN log in any of :data:`FORMATS`, tolerant of a killed writer.

    Text formats are cut at the last newline before parsing; a BLF file is read
    until python-can's reader fails on a torn object at the end.  ASC is read
    with ``relative_timestamp=False`` (epoch times).
    """
    path = Path(path)
    fmt = path.suffix.lower()
    raw = path.read_bytes()
    if not raw:
        # What a writer killed before its first flush leaves (python-can's BLF reader would raise
        # on the missing header): no frame, nothing torn.
        return CanLog([], False, None)
    torn = False
    kwargs: dict[str, Any] = {}
    if fmt == ".blf":
        src: Any = io.BytesIO(raw)
        reader_cls: Any = can.BLFReader
    elif fmt in FORMATS:
        end = raw.rfind(b"\n") + 1
        torn = end != len(raw)
        src = io.StringIO(raw[:end].decode("ascii", errors="replace"))
        reader_cls = {".asc": can.ASCReader, ".log": can.CanutilsLogReader, ".csv": can.CSVReader}[fmt]
        if fmt == ".asc":
            kwargs["relative_timestamp"] = False
    else:
        raise ValueError(f"{path}: extension {path.suffix!r} is not one of {list(FORMATS)}")
    frames: list[Frame] = []
    error = None
    try:
        for m in reader_cls(src, **kwargs):
            if m.is_error_frame or m.is_remote_frame:
                continue
            frames.append(Frame(m.timestamp, m.arbitration_id, bytes(m.data), m.is_rx, m.channel, m.is_fd))
    except Exception as exc:  # noqa: BLE001 - a torn tail, reported
        torn = True
        error = f"{type(exc).__name__}: {exc}"
    return CanLog(frames, torn, error)

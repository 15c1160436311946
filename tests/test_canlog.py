"""CAN log recorder (drivers/canlog.py): formats, the CanLink tap, bounded ring, SIGKILL."""
from __future__ import annotations

import threading
import time
import uuid
from pathlib import Path

import can
import pytest

from drivers.bus import BusConfig, open_link
from drivers.canlog import FORMATS, CanRecorder, read_frames
from conftest import sigkill_writer_child

ROOT = Path(__file__).resolve().parent.parent


def log_reader(path: Path):
    """can.LogReader with epoch times for every format (ASC defaults to relative ones)."""
    kwargs = {"relative_timestamp": False} if path.suffix == ".asc" else {}
    return list(can.LogReader(path, **kwargs))


def sample_frames(n: int, t0_ns: int, fd: bool = False):
    """Frames with every DLC, both directions, IDs over the 11-bit range, uneven spacing."""
    out = []
    t = t0_ns
    for i in range(n):
        t += 137_000 + (i % 7) * 11_000
        size = (i % 65) if fd else (i % 9)
        data = bytes((i * 7 + k) & 0xFF for k in range(size))
        out.append((t, (i * 97) % 0x800, data, i % 3 != 0))
    return out


# --------------------------------------------------------------------------------------
# Round trips


@pytest.mark.parametrize("ext", FORMATS)
def test_round_trip_through_can_logreader(tmp_path, ext):
    path = tmp_path / f"frames{ext}"
    t0 = time.monotonic_ns()
    frames = sample_frames(500, t0)
    # the first frame 43.5 ms past a whole second: a millisecond field < 100 (python-can's
    # ASCWriter writes it unpadded, which reads back 0.39 s off; _AscWriter pads it)
    off = (time.time_ns() // 1_000_000_000) * 1_000_000_000 + 43_500_000 - frames[0][0]
    rec = CanRecorder(path, channel="arcnn3", epoch_offset_ns=off)
    for f in frames:
        rec.put(*f)
    stats = rec.close()
    assert stats["frames_written"] == len(frames) and stats["dropped"] == 0 and stats["error"] is None
    back = log_reader(path)
    assert len(back) == len(frames)
    off = rec.epoch_offset_ns
    for (t_ns, can_id, data, is_rx), m in zip(frames, back):
        assert m.arbitration_id == can_id and not m.is_extended_id
        assert bytes(m.data) == data and m.dlc == len(data)
        # epoch seconds to the µs (float epoch seconds resolve ~0.24 µs)
        assert abs(m.timestamp - (t_ns + off) * 1e-9) < 1.5e-6, (ext, m.timestamp, (t_ns + off) * 1e-9)
        if ext != ".csv":  # python-can's CSV has no direction and no channel
            assert m.is_rx == is_rx
    if ext in (".blf", ".asc"):
        assert {m.channel for m in back} == {3}  # the digits of "arcnn3"
    elif ext == ".log":
        assert {m.channel for m in back} == {"arcnn3"}
    # the project's reader agrees and sees a complete file
    log = read_frames(path)
    assert not log.torn and log.error is None
    assert [(f.can_id, f.data) for f in log.frames] == [(c, d) for _, c, d, _ in frames]


@pytest.mark.parametrize("ext", [".blf", ".asc", ".log"])
def test_fd_frames_round_trip(tmp_path, ext):
    path = tmp_path / f"fd{ext}"
    frames = sample_frames(130, time.monotonic_ns(), fd=True)
    frames = [f for f in frames if len(f[2]) in (0, 1, 8, 12, 16, 20, 24, 32, 48, 64)]
    with CanRecorder(path, channel="can1", fd=True) as rec:
        for f in frames:
            rec.put(*f)
    back = log_reader(path)
    assert [(m.arbitration_id, bytes(m.data), m.is_fd) for m in back] == [(c, d, True) for _, c, d, _ in frames]


@pytest.mark.parametrize("ext", FORMATS)
def test_complete_log_after_every_flush(tmp_path, ext):
    """While the recorder runs, each flush leaves a file python-can reads in full (BLF: header rewritten)."""
    path = tmp_path / f"live{ext}"
    frames = sample_frames(300, time.monotonic_ns())
    rec = CanRecorder(path, flush_interval_s=5.0, poll_s=1.0)  # only the explicit flushes below
    try:
        for part in (frames[:100], frames[100:300]):
            for f in part:
                rec.put(*f)
            assert rec.flush()
            n = frames.index(part[-1]) + 1
            back = log_reader(path)
            assert [bytes(m.data) for m in back] == [d for _, _, d, _ in frames[:n]]
            assert abs(back[0].timestamp - (frames[0][0] + rec.epoch_offset_ns) * 1e-9) < 1.5e-6
    finally:
        rec.close()


def test_empty_recording_is_a_valid_log(tmp_path):
    for ext in FORMATS:
        path = tmp_path / f"empty{ext}"
        CanRecorder(path).close()
        assert log_reader(path) == []


def test_unknown_extension_refused(tmp_path):
    with pytest.raises(ValueError, match="extension"):
        CanRecorder(tmp_path / "x.mf4")
    with pytest.raises(ValueError, match="power of two"):
        CanRecorder(tmp_path / "x.blf", capacity=1000)


# --------------------------------------------------------------------------------------
# The tap on CanLink


def test_link_tap_logs_exactly_the_counted_frames(tmp_path):
    cfg = BusConfig(interface="virtual", channel=f"arcnn-test-{uuid.uuid4().hex[:12]}")
    with open_link(cfg) as a, open_link(cfg, rx_ids=[0x101, 0x102]) as b:
        rec_a = CanRecorder.for_link(a, tmp_path / "a.log")
        rec_b = CanRecorder.for_link(b, tmp_path / "b.log")
        assert a.tap is rec_a and b.tap is rec_b
        sent = []
        for i in range(300):
            can_id = (0x101, 0x102, 0x155)[i % 3]  # 0x155 is foreign to b: not counted, not logged
            data = i.to_bytes(2, "little")
            assert a.send(can_id, data)
            sent.append((can_id, data))
        got = []
        while (f := b.recv(0.05)) is not None:
            got.append(f)
        rec_a.close()
        rec_b.close()
        assert a.tap is None and b.tap is None  # close() detaches
        assert a.tx_frames == 300 and b.rx_frames == 200 and b.rx_foreign == 100
    log_a, log_b = read_frames(tmp_path / "a.log").frames, read_frames(tmp_path / "b.log").frames
    assert [(f.can_id, f.data, f.is_rx) for f in log_a] == [(c, d, False) for c, d in sent]
    assert [(f.can_id, f.data, f.is_rx) for f in log_b] == [(c, d, True) for c, d, _ in got]
    # receipt stamps are the ones recv() returned, on the epoch scale
    off = rec_b.epoch_offset_ns
    assert all(abs(f.timestamp - (t + off) * 1e-9) < 1.5e-6 for f, (_, _, t) in zip(log_b, got))


# --------------------------------------------------------------------------------------
# Bounded ring


def test_full_ring_drops_and_counts(tmp_path):
    rec = CanRecorder(tmp_path / "x.blf", capacity=16, start=False)
    frames = sample_frames(40, 0)
    for f in frames:
        rec.put(*f)
    assert rec.dropped == 24
    stats = rec.close()
    assert stats["frames_written"] == 16 and stats["dropped"] == 24
    assert [bytes(m.data) for m in log_reader(rec.path)] == [d for _, _, d, _ in frames[:16]]


class GatedRecorder(CanRecorder):
    """A writer thread that cannot take anything until the gate opens (a stalled disk)."""

    def __init__(self, *a, **kw):
        self.gate = threading.Event()
        super().__init__(*a, **kw)

    def _drain(self, chunk: int = 512) -> None:
        self.gate.wait()
        super()._drain(chunk)


def test_stalled_writer_never_blocks_the_producer(tmp_path):
    rec = GatedRecorder(tmp_path / "x.asc", capacity=256, poll_s=0.01, flush_interval_s=0.05)
    n = 10_000
    done = threading.Event()

    def producer():
        for i in range(n):
            rec.put(1_000_000 * i, 0x100, i.to_bytes(4, "little"), True)
        done.set()

    th = threading.Thread(target=producer)
    th.start()
    th.join(60)
    finished_while_stalled = done.is_set() and not rec.gate.is_set()
    rec.gate.set()
    stats = rec.close()
    assert finished_while_stalled, "the producer waited for the writer"
    assert stats["dropped"] == n - 256 and stats["frames_written"] == 256
    assert [int.from_bytes(m.data, "little") for m in log_reader(rec.path)] == list(range(256))


def test_two_producers_every_frame_accounted(tmp_path):
    """send() and recv() may run on two threads: each frame is written once or counted lost."""
    rec = CanRecorder(tmp_path / "x.log", capacity=64, poll_s=0.005, flush_interval_s=0.01)
    n = 4000

    def producer(is_rx: bool):
        for i in range(n):
            rec.put(i, 0x200 + is_rx, i.to_bytes(2, "little"), is_rx)

    threads = [threading.Thread(target=producer, args=(d,)) for d in (False, True)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    stats = rec.close()
    frames = read_frames(rec.path).frames
    keys = [(f.is_rx, int.from_bytes(f.data, "little")) for f in frames]
    assert len(keys) == len(set(keys)), "a frame was written twice"
    assert len(frames) == stats["frames_written"]
    assert stats["frames_written"] + stats["dropped"] + stats["overwritten"] == 2 * n


def test_unpackable_frame_counted_and_does_not_stall(tmp_path):
    rec = CanRecorder(tmp_path / "x.csv", start=False)
    rec.put(1, 0x100, b"\x01", True)
    rec.put(2, 1 << 40, b"\x02", True)  # ID beyond 32 bits
    rec.put(3, 0x100, "not bytes", True)
    rec.put(4, 0x100, b"\x04", True)
    stats = rec.close()
    assert stats["rejected"] == 2 and stats["frames_written"] == 2
    assert [bytes(m.data) for m in log_reader(rec.path)] == [b"\x01", b"\x04"]


# --------------------------------------------------------------------------------------
# SIGKILL

_CHILD = r"""
import sys, time
from drivers.canlog import CanRecorder
out = sys.argv[1]
recs = [CanRecorder(f"{out}/kill{ext}", channel="can0") for ext in (".blf", ".asc", ".log", ".csv")]
print("ready", flush=True)
i = 0
next_t = time.monotonic()
while True:
    t = time.monotonic_ns()
    for r in recs:   # 1 frame per ms: less than one BLF container (128 KiB) in 2 s
        r.put(t, 0x123, i.to_bytes(4, "little"), True)
    i += 1
    if i % 100 == 0:
        print(i, time.time(), flush=True)   # frames put before this wall time
    next_t += 1e-3
    d = next_t - time.monotonic()
    if d > 0:
        time.sleep(d)
"""


def test_sigkill_keeps_everything_older_than_one_second(tmp_path):
    must, t_kill = sigkill_writer_child(_CHILD, tmp_path)  # frames put one second before the kill
    assert must >= 500, f"the child produced too little to test ({must} frames)"
    for ext in FORMATS:
        path = tmp_path / f"kill{ext}"
        log = read_frames(path)
        seq = [int.from_bytes(f.data, "little") for f in log.frames]
        assert seq == list(range(len(seq))), f"{ext}: frames missing or out of order"
        assert len(seq) >= must, f"{ext}: {len(seq)} frames read back, {must} were older than 1 s"
        # on the epoch scale (a killed BLF keeps its start time: the header is rewritten at each flush)
        assert t_kill - 3.0 < log.frames[-1].timestamp < t_kill, (ext, log.frames[-1].timestamp, t_kill)
        # python-can's own reader reads the killed file as well (no torn tail here in practice)
        if not log.torn:
            assert len(log_reader(path)) == len(seq)


def test_an_empty_file_is_an_empty_log_not_a_torn_one(tmp_path):
    """What a writer killed before its first flush leaves: 0 bytes (BLF's reader raised on it)."""
    for ext in FORMATS:
        path = tmp_path / f"killed{ext}"
        path.write_bytes(b"")
        log = read_frames(path)
        assert log.frames == [] and not log.torn and log.error is None, (ext, log)


def test_a_full_disk_at_close_is_an_error_not_an_exception(tmp_path):
    """`run` on a full disk ended in an OSError traceback from close() (the file's last flush)."""
    path = tmp_path / "full.blf"
    path.symlink_to("/dev/full")  # every write: ENOSPC
    rec = CanRecorder(path, start=False)
    for k in range(100):
        rec.put(k * 1000, 0x101, b"\x01\x02", True)
    stats = rec.close()  # must not raise
    assert stats["error"] is not None and "28" in stats["error"], stats

"""Signal log (runtime/record/signals.py, reader.py): round trip, numpy one-liner, size, bounded ring, SIGKILL; summary.json."""
from __future__ import annotations

import json
import lzma
import math
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

from runtime.record.reader import read_records, read_signals
from runtime.record.signals import SignalWriter, Summary, write_json_atomic
from conftest import sigkill_writer_child

ROOT = Path(__file__).resolve().parent.parent

TYPES = ("f8", "f4", "i8", "i4", "i2", "i1", "u8", "u4", "u2", "u1", "b1")


def typed_rows(n: int):
    rng = np.random.default_rng(5)
    rows = []
    for k in range(n):
        rows.append((k * 1e-3, float(rng.normal()), int(rng.integers(-2**62, 2**62)), int(rng.integers(-2**31, 2**31)),
                     -32768 + k % 65536, -128 + k % 256, 2**64 - 1 - k, k, k % 65536, k % 256, bool(k % 2)))
    return rows


def test_round_trip_every_dtype_and_the_numpy_one_liner(tmp_path):
    path = tmp_path / "signals.npy.xz"
    cols = [f"c_{d}" for d in TYPES]
    rows = typed_rows(3000)
    with SignalWriter(path, cols, TYPES) as w:
        for r in rows:
            assert w.put(r)
    assert w.stats()["rows_written"] == 3000 and w.error is None
    a = np.load(lzma.open(path))  # the documented one-liner
    assert a.dtype.names == tuple(cols) and len(a) == 3000
    for j, d in enumerate(TYPES):
        want = np.array([r[j] for r in rows], dtype=np.dtype(d))
        assert np.array_equal(a[cols[j]], want), d
    log = read_records(path)
    assert log.header_rows == 3000 and log.torn_bytes == 0 and np.array_equal(log.records, a)
    names, arr = read_signals(path)
    assert names == tuple(cols) and arr.shape == (3000, len(cols)) and arr.dtype == np.float64
    assert np.array_equal(arr[:, 0], a["c_f8"]) and np.array_equal(arr[:, 3], a["c_i4"].astype(float))


def test_xz_tool_reads_it(tmp_path):
    xz = __import__("shutil").which("xz")
    if xz is None:
        pytest.skip("xz (xz-utils) not installed")
    path = tmp_path / "signals.npy.xz"
    with SignalWriter(path, ["t", "y"], ["f8", "f4"]) as w:
        for k in range(2000):
            w.put((k * 1e-3, math.sin(k * 1e-3)))
    npy = tmp_path / "signals.npy"
    npy.write_bytes(subprocess.run([xz, "-dc", str(path)], check=True, capture_output=True).stdout)
    assert np.array_equal(np.load(npy), np.load(lzma.open(path)))


def test_readable_while_being_written(tmp_path):
    path = tmp_path / "signals.npy.xz"
    w = SignalWriter(path, ["t", "y"], "f8")
    try:
        assert len(np.load(lzma.open(path))) == 0
        for k in range(100):
            w.put((k, -k))
        assert w.flush()
        a = np.load(lzma.open(path))
        assert len(a) == 100 and a["y"][-1] == -99
        for k in range(100, 250):
            w.put((k, -k))
        assert w.flush()
        assert len(np.load(lzma.open(path))) == 250
    finally:
        w.close()


def test_torn_last_stream_is_dropped(tmp_path):
    """What a kill inside a write leaves: the one-liner and read_records read up to the last whole block."""
    path = tmp_path / "signals.npy.xz"
    w = SignalWriter(path, ["k"], "i4", max_block_rows=100, start=False)
    for k in range(250):  # blocks of 100, 100, 50
        w.put((k,))
    w.close()
    whole = path.read_bytes()
    log = read_records(path)
    assert list(log.records["k"]) == list(range(250))
    last = whole.rfind(b"\xfd7zXZ\x00")  # the last stream: rows 200..249
    path.write_bytes(whole[:last + (len(whole) - last) // 2])  # cut in its middle; the header still says 250
    log = read_records(path)
    assert list(log.records["k"]) == list(range(200)) and log.torn_bytes > 0 and log.header_rows == 250
    # a header counting rows the file no longer has (a power loss before the fsync): numpy refuses
    with pytest.raises((EOFError, ValueError)):
        np.load(lzma.open(path))
    # a bit flipped inside a complete stream: its CRC fails, reading stops before it
    bad = bytearray(whole)
    bad[last - 40] ^= 0x10
    path.write_bytes(bytes(bad))
    log = read_records(path)
    assert len(log.records) < 250 and list(log.records["k"]) == list(range(len(log.records))) and log.torn_bytes


# --------------------------------------------------------------------------------------
# Size against today's CSV


# The record `sim --out` writes for a run, against the CSV it wrote for the same run before
# run records (runtime.sim.report.write_signals: '%.9g').  PID case 1 is the worst of the 12
# runs (0.228-0.24: PID's CSV has the fewest columns), ARCNN case 1 typical (~0.20);
# `python3 benchmarks/bench_record_loop.py --sizes` measures all 12.
@pytest.mark.parametrize("run", [("pid", 1), ("arcnn", 1)])
def test_record_at_most_a_quarter_of_the_csv(tmp_path, rig_cfg, run):
    from conftest import replace_path
    from runtime.sim.record import Record
    from runtime.sim.report import write_signals
    from runtime.sim.runs import simulate

    controller, case = run
    out = tmp_path / "out"
    res = simulate(replace_path(rig_cfg, "record.dir", str(out)), controller, case, "bus")
    csv_bytes = write_signals(res, tmp_path).stat().st_size
    path = out / f"{controller}_case{case}" / "signals.npy.xz"
    ratio = path.stat().st_size / csv_bytes
    assert ratio <= 0.25, f"{run}: {ratio:.3f} of the CSV's {csv_bytes} bytes"
    # ... and it holds what the CSV held: every row, the command bit for bit, the truth
    back = np.load(lzma.open(path))
    rec = Record(path.parent)
    assert len(back) == len(res.signals) == 20_000
    assert np.array_equal(back["command_v"], res.column("command_v"))
    # t as the node formed it, (t_ns - t0)·1e-9 (t0 = 0 in lockstep), from cycle and the period
    assert np.array_equal(rec.column("t"), back["t_ns"].astype(np.float64) * 1e-9)
    assert np.allclose(rec.column("t"), res.column("t"), rtol=1e-15, atol=0)
    # the position to 36 significant bits, the sensor error to 16 (runtime.node.recorder.KEEP_BITS)
    y, se = res.column("position_m"), rec.column("sensor_error_m")
    assert np.all(np.abs(rec.column("true_position_m") - y) <= 2.0 ** -36 * np.abs(y) + 2.0 ** -16 * np.abs(se))
    assert np.allclose(back["true_p1_pa"], res.column("p1_pa"), rtol=2.0 ** -16, atol=0)


# --------------------------------------------------------------------------------------
# Loop path: bounded, counted, never blocking


def test_full_ring_drops_and_counts(tmp_path):
    w = SignalWriter(tmp_path / "s.npy.xz", ["k"], "i4", capacity_rows=8, start=False)
    accepted = [w.put((k,)) for k in range(20)]
    assert accepted == [True] * 8 + [False] * 12 and w.dropped == 12
    stats = w.close()
    assert stats["rows_written"] == 8 and stats["dropped"] == 12
    assert list(np.load(lzma.open(w.path))["k"]) == list(range(8))
    assert not w.put((99,)) and w.dropped == 13  # after close: dropped, counted


class GatedWriter(SignalWriter):
    def __init__(self, *a, **kw):
        self.gate = threading.Event()
        super().__init__(*a, **kw)

    def _write_pending(self) -> int:
        self.gate.wait()
        return super()._write_pending()


def test_stalled_writer_never_blocks_the_producer(tmp_path):
    w = GatedWriter(tmp_path / "s.npy.xz", ["k", "x"], ["i4", "f8"], capacity_rows=256,
                    poll_s=0.01, flush_interval_s=0.02)
    n = 10_000
    done = threading.Event()

    def producer():
        for k in range(n):
            w.put((k, k * 0.5))
        done.set()

    th = threading.Thread(target=producer)
    th.start()
    th.join(60)
    finished_while_stalled = done.is_set() and not w.gate.is_set()
    w.gate.set()
    stats = w.close()
    assert finished_while_stalled, "the producer waited for the writer"
    assert stats["dropped"] == n - 256 and stats["rows_written"] == 256
    assert list(np.load(lzma.open(w.path))["k"]) == list(range(256))


def test_bad_rows_rejected_or_clipped_never_raised(tmp_path):
    w = SignalWriter(tmp_path / "s.npy.xz", ["a", "b", "c"], ["f8", "f4", "i2"], start=False)
    assert w.put((1.0, 2.0, 3))
    assert not w.put((1.0, 2.0))  # too short
    assert not w.put((1.0, "x", 3))  # not a number
    assert not w.put((1.0, 2.0, 40_000))  # beyond int16
    assert w.put((1e300, -1e300, 4))  # float64 keeps it; float32 stores -inf
    assert w.put((2.0, math.nan, 5))
    stats = w.close()
    assert stats["rejected"] == 3 and stats["clipped"] == 1 and stats["rows_written"] == 3
    a = np.load(lzma.open(w.path))
    assert list(a["a"]) == [1.0, 1e300, 2.0] and a["b"][1] == -np.inf and math.isnan(a["b"][2])


def test_wide_rows_without_the_delta_filter(tmp_path):
    cols = [f"x{i}" for i in range(40)]  # 320 bytes a row: beyond xz's delta distance
    with SignalWriter(tmp_path / "s.npy.xz", cols, "f8") as w:
        for k in range(300):
            w.put(tuple(float(k + i) for i in range(40)))
    assert w._filters[0]["id"] == lzma.FILTER_LZMA2
    a = np.load(lzma.open(w.path))
    assert len(a) == 300 and a["x39"][-1] == 299 + 39


def test_column_checks():
    with pytest.raises(ValueError, match="unique"):
        SignalWriter("/nonexistent/x", ["a", "a"])
    with pytest.raises(ValueError, match="dtypes"):
        SignalWriter("/nonexistent/x", ["a", "b"], ["f8"])
    with pytest.raises(ValueError, match="not in"):
        SignalWriter("/nonexistent/x", ["a"], ["f16"])
    with pytest.raises(ValueError, match="unknown columns"):
        SignalWriter("/nonexistent/x", ["a"], {"b": "f4"})


# --------------------------------------------------------------------------------------
# SIGKILL

_CHILD = r"""
import sys, time, math
from runtime.record.signals import SignalWriter
w = SignalWriter(sys.argv[1], ["k", "t", "y"], ["i8", "f8", "f4"])
print("ready", flush=True)
k = 0
next_t = time.monotonic()
while True:
    w.put((k, time.time(), math.sin(k * 1e-3)))
    k += 1
    if k % 100 == 0:
        print(k, time.time(), flush=True)   # rows put before this wall time
    next_t += 1e-3
    d = next_t - time.monotonic()
    if d > 0:
        time.sleep(d)
"""


def test_sigkill_keeps_everything_older_than_one_second(tmp_path):
    path = tmp_path / "signals.npy.xz"
    must, t_kill = sigkill_writer_child(_CHILD, path)  # rows put one second before the kill
    assert must >= 500, f"the child produced too little to test ({must} rows)"
    log = read_records(path)
    k = log.records["k"]
    assert list(k) == list(range(len(k)))
    assert len(k) >= must, f"{len(k)} rows read back, {must} were older than 1 s"
    assert log.records["t"][-1] < t_kill
    # the one-liner reads the killed file too: the rows its header counts, a prefix of the above
    a = np.load(lzma.open(path))
    assert len(a) == log.header_rows and len(a) >= must and np.array_equal(a, log.records[:len(a)])


# --------------------------------------------------------------------------------------
# summary.json


def test_summary_is_written_atomically_and_merged(tmp_path):
    path = tmp_path / "summary.json"
    s = Summary(path, {"record": {"session": "abc"}})
    s.write(metrics={"rms_error_m": 1.5e-6, "steady_max_error_m": math.inf}, frames=np.int64(7))
    s.write(record={"closed": "now"})
    back = json.loads(path.read_text())
    assert back["record"] == {"session": "abc", "closed": "now"}
    # Valid JSON: +inf is null (runtime/record/jsonsafe.py), not the token Infinity.
    assert back["metrics"]["steady_max_error_m"] is None and back["frames"] == 7
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]  # no temporary left


def test_failed_json_write_leaves_the_old_file(tmp_path):
    path = tmp_path / "summary.json"
    write_json_atomic(path, {"ok": 1})
    with pytest.raises(TypeError):
        write_json_atomic(path, {"bad": object()})
    assert json.loads(path.read_text()) == {"ok": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def _written(path, rows=300):
    with SignalWriter(path, ["t_ns", "x", "n"], {"t_ns": "i8", "n": "u2"}, max_block_rows=64) as w:
        for k in range(rows):
            w.put((k * 1000, k * 0.5, k % 7))
    return path.read_bytes()


@pytest.mark.parametrize("old, new", [(b"'<f8'", b"'>f8'"),   # one bit: every x byte-swapped
                                      (b"'<u2'", b"'<u8'"),   # a wider column: rows misaligned
                                      (b"('x',", b"('x'&"),   # numpy's parser raised tokenize.TokenError
                                      (b"'<i8'", b"'<c8'")])  # a type the writer never writes
def test_a_damaged_header_is_refused_not_misread(tmp_path, old, new):
    """Stream 0 (the NPY header) has no checksum: a flipped byte there changed the column types
    silently, or raised a traceback, where the row streams' CRC32 catches any flip in the rows."""
    path = tmp_path / "signals.npy.xz"
    raw = _written(path)
    assert read_records(path).records["x"][3] == 1.5
    assert raw.count(old) == 1
    path.write_bytes(raw.replace(old, new))
    with pytest.raises(ValueError, match="damaged NPY header"):
        read_records(path)

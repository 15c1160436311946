"""Run records of every run: real time at 1 kHz, SIGKILL, segments and retention, sim --out, systemd paths."""
from __future__ import annotations

import collections
import dataclasses
import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drivers.canlog import read_frames
from runtime.config.tree import load_config
from runtime.errors import ConfigError
from runtime.frames import layout_for
from runtime.node.recorder import TRUTH_BITS
from runtime.record.reader import read_records
from runtime.rt.recording import LoopRecording, records_base
from runtime.sim.record import Record, find_records

from conftest import CONFIGS, ROOT, replace_path, reaped

CLI = [sys.executable, "-m", "runtime.cli"]


def only_record(base: Path) -> Path:
    recs = find_records(base)
    assert len(recs) == 1, recs
    return recs[0]


def run_cli(args, timeout=120):
    proc = subprocess.run(CLI + args, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def check_real_time_record(path: Path, summary: dict, duration_s: float):
    """The CAN log holds exactly the frames the nodes counted; one signal-log row per cycle."""
    assert summary["record_path"] == str(path)
    layout = layout_for(load_config(path / "config.yaml"))
    ids = {name: layout[name].can_id for name in ("sync", "valve", "controller_status", "position", "pressure")}

    log = read_frames(path / "can.blf")
    assert not log.torn
    tx = collections.Counter(f.can_id for f in log.frames if not f.is_rx)
    rx = collections.Counter(f.can_id for f in log.frames if f.is_rx)
    link = summary["link"]
    assert link["tx_errors"] == 0
    # The controller link: every frame it sent and every frame it handed to the node, no more.
    assert sum(tx.values()) == link["tx_frames"] and sum(rx.values()) == link["rx_frames"]
    for name in ("sync", "valve", "controller_status"):
        assert tx[ids[name]] == summary["frames_sent"][name], name
    assert set(rx) <= {ids["position"], ids["pressure"]}
    # What the emulator sent, the controller received (the last cycle's answer may still be queued).
    emu = summary["emulator"]["frames_sent"]
    for name in ("position", "pressure"):
        assert 0 <= emu[name] - rx[ids[name]] <= 2, (name, emu[name], rx[ids[name]])
    # ... and what the controller sent (SYNC, valve), the emulator received, but for what followed its last poll.
    sent_to_emulator = tx[ids["sync"]] + tx[ids["valve"]]
    assert 0 <= sent_to_emulator - summary["emulator"]["link"]["rx_frames"] <= 3

    sig = read_records(path / "signals.npy.xz")
    rows = sig.records
    assert sig.torn_bytes == 0 and sig.header_rows == len(rows)
    assert len(rows) == summary["cycles"] == summary["loop"]["cycles"]
    assert summary["cycles"] >= int(duration_s * 1000) - 1
    assert summary["recording"]["rows_dropped"] == 0 and summary["recording"]["frames_dropped"] == 0
    period = 1_000_000
    d = np.diff(rows["t_ns"])
    assert np.all(d > 0) and np.all(d % period == 0)  # scheduled instants: whole periods, missed ones skipped
    assert np.array_equal(np.diff(rows["cycle"]), d // period)
    assert np.array_equal(rows["cycles"], np.arange(1, len(rows) + 1))
    # Row by row the same sequence as the log: SYNC counter = cycle number mod 256.
    sync = [f for f in log.frames if not f.is_rx and f.can_id == ids["sync"]]
    counters = [layout["sync"].decode(f.data)[0] for f in sync[: len(rows)]]
    assert counters == list(rows["cycle"][: len(counters)] % 256)
    valve = [layout["valve"].decode(f.data)[0] for f in log.frames if not f.is_rx and f.can_id == ids["valve"]]
    assert np.allclose(valve[: len(rows)], np.clip(rows["command_v"], -32.768, 32.767), atol=0.5e-3 + 1e-12)
    rec = Record(path)
    assert rec.emulated and rec.real_time and rec.controller == "arcnn"
    stepped = int(np.sum(rows["stepped"] == 1))
    assert 0 < stepped <= summary["armed_cycles"]
    if summary["fault"] == "NONE":
        assert stepped > 0.9 * len(rows)
    else:  # this VM's host stalls it now and then, and the axis then drifts off (test_daemon.py)
        assert summary["fault"] in ("TRACKING_ERROR", "OVERRUN_STREAK"), summary["fault"]
        assert np.all(rows["state"][-10:] == 4)  # FAULT, as the summary says
    # z1 is not stored twice: the reader gives it as the stored error.
    assert "z1" not in rec.columns and np.array_equal(rec.column("z1"), rec.column("error_m"), equal_nan=True)
    return summary, rec


def test_a_short_real_time_run_records_every_frame_and_cycle(rt_run):
    check_real_time_record(*rt_run, 2.0)


@pytest.mark.slow
def test_a_10_s_run_at_1_khz_records_every_frame_and_cycle(tmp_path):
    base = tmp_path / "runs"
    proc = run_cli(["run", "--duration-s", "10", "--record", str(base), "--json"])
    summary, rec = check_real_time_record(only_record(base), json.loads(proc.stdout), 10.0)
    assert len(rec) >= 9999


_KILL_CHILD = r"""
import sys
from runtime.cli import main
sys.exit(main(["run", "--record", sys.argv[1]]))
"""


def test_sigkill_leaves_a_record_that_reads_back_up_to_the_last_second(tmp_path):
    base = tmp_path / "runs"
    child = subprocess.Popen([sys.executable, "-c", _KILL_CHILD, str(base)], cwd=ROOT, stderr=subprocess.PIPE,
                             text=True)
    with reaped(child):
        deadline = time.monotonic() + 30
        while not find_records(base) and time.monotonic() < deadline:  # the folder and its writers exist
            time.sleep(0.1)
        assert find_records(base), "no record appeared"
        time.sleep(3.0)
        kill_mono_ns, kill_wall = time.monotonic_ns(), time.time()
        os.kill(child.pid, signal.SIGKILL)
        child.communicate(timeout=10)
    path = only_record(base)
    sig = read_records(path / "signals.npy.xz")
    rows = sig.records
    assert len(rows) > 1000, "the child recorded too little to test"
    # Every row older than a second is there, in order, with no gap.
    assert rows["t_ns"][-1] >= kill_mono_ns - 1_000_000_000, (kill_mono_ns - rows["t_ns"][-1]) / 1e9
    assert np.all(np.diff(rows["t_ns"]) > 0)
    assert np.array_equal(rows["cycles"], np.arange(1, len(rows) + 1))
    log = read_frames(path / "can.blf")
    assert log.frames and log.frames[-1].timestamp >= kill_wall - 1.0
    # The summary of the start is there (the periodic one comes every 10 s); report and replay take it.
    meta = json.loads((path / "summary.json").read_text())["record"]
    assert meta["role"] == "run" and meta["columns"][0] == "t_ns"
    from runtime.sim.replay import replay

    res = replay(path)
    assert res["match"], res
    assert res["cycles"] > 1000


# --------------------------------------------------------------------------------------
# Segments and retention, in-process, driven as the loop and housekeeping threads drive them


class FakeSupervisor:
    def __init__(self):
        from runtime.control.supervisor import State

        self.State = State
        self.state = State.WAIT_SENSORS
        self.enable_requested = True
        self.valid_cycles = 0

    @property
    def armed(self):
        return self.state == self.State.ARMED


def small_cfg(**record):
    cfg = load_config(CONFIGS / "emulated-rig.yaml")
    return dataclasses.replace(cfg, record=dataclasses.replace(cfg.record, **record))


def test_segments_at_each_re_arming_and_on_time_and_retention_said_in_the_journal(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="arcnn-hil")
    clock = [0.0]
    cfg = small_cfg(segment_minutes=1.0, retention_mb=0.0)
    rec = LoopRecording(cfg, tmp_path, "control", ("k", "state"), ("i8", "u1"), name="control-test",
                        clock=lambda: clock[0])
    sup = FakeSupervisor()
    S = sup.State
    arm_after = cfg.supervisor.arm_after_valid_cycles
    script = []  # (k, state) the loop goes through: arm, fault, reset, arm again
    script += [(k, S.WAIT_SENSORS) for k in range(0, 5)]
    script += [(k, S.ARMED) for k in range(5, 40)]
    script += [(k, S.FAULT) for k in range(40, 60)]
    script += [(k, S.WAIT_SENSORS) for k in range(60, 60 + arm_after - 1)]
    script += [(k, S.ARMED) for k in range(60 + arm_after - 1, 120)]
    rec.tick()  # housekeeping opened the spare
    cut_at = None
    for k, state in script:
        sup.valid_cycles = k - 59 if 60 <= k else 0
        before = rec.active
        rec.before_cycle(sup)
        if rec.active is not before:
            cut_at = k
            rec.tick()  # housekeeping names the new segment
        sup.state = state
        assert rec.put((k, int(state)))
    # The cut falls before the first cycle that could arm again, not at the first arming.
    assert cut_at == 60 + arm_after - 2
    clock[0] = 61.0
    rec.tick()  # a minute old: the loop switches before its next cycle
    assert rec.rotate_requested
    rec.before_cycle(sup)
    rec.put((120, int(S.ARMED)))
    rec.close({"cycles": 121})
    segs = find_records(tmp_path)
    assert len(segs) == 3
    metas = [json.loads((s / "summary.json").read_text())["record"] for s in segs]
    assert [m["reason"] for m in metas] == ["start", "arming", "interval"]
    assert [m["segment"] for m in metas] == [0, 1, 2] and len({m["session"] for m in metas}) == 1
    assert metas[1]["previous"] == segs[0].name and metas[0]["next"] == segs[1].name
    ks = [read_records(s / "signals.npy.xz").records["k"] for s in segs]
    assert list(np.concatenate(ks)) == list(range(121))  # every row once, in order
    assert ks[1][0] == cut_at and ks[2][0] == 120
    for s in segs:  # each segment is a record on its own: config and layout files beside it
        assert {"config.yaml", "frames.yaml", "arcnn-hil.dbc"} <= {p.name for p in s.iterdir()}
        load_config(s / "config.yaml")
    assert not list(tmp_path.glob(".staging-*"))
    text = caplog.text
    assert "new segment" in text and "(arming)" in text and "(interval)" in text


def test_retention_removes_the_oldest_records_and_says_so(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="arcnn-hil")
    base = tmp_path / "records"
    base.mkdir()
    old = []
    for i in range(3):  # three older records of 0.4 MB each
        d = base / f"2020-01-0{i + 1}T00-00-00_control"
        d.mkdir()
        (d / "summary.json").write_text("{}")
        (d / "signals.npy.xz").write_bytes(os.urandom(400_000))
        old.append(d)
    cfg = small_cfg(retention_mb=0.5)
    rec = LoopRecording(cfg, base, "control", ("k",), ("i8",), name="control-now")
    rec.close({})
    # 1.2 MB of old records and the new one, limit 0.5 MB: the two oldest go, the newest old one stays.
    assert not old[0].exists() and not old[1].exists() and old[2].exists()
    assert rec.path.exists()
    assert sum(f.stat().st_size for f in base.rglob("*") if f.is_file()) <= 500_000
    removals = [r.getMessage() for r in caplog.records if r.getMessage().startswith("record: retention")]
    assert len(removals) == 2 and old[0].name in removals[0] and old[1].name in removals[1]


def test_where_records_go(tmp_path, monkeypatch):
    cfg = small_cfg()
    env = {"STATE_DIRECTORY": f"{tmp_path}/state:/other", "INVOCATION_ID": "x"}
    assert records_base(cfg, env=env) == tmp_path / "state" / "records"
    assert records_base(cfg, "given", env=env) == Path("given")
    assert records_base(small_cfg(dir="/data/rec"), env=env) == Path("/data/rec")
    assert records_base(cfg, env={"ARCNN_HIL_RECORD_DIR": str(tmp_path)}) == tmp_path
    assert records_base(cfg, env={}) == Path("runs")
    with pytest.raises(ConfigError, match="StateDirectory="):  # a unit without a state directory
        records_base(cfg, env={"INVOCATION_ID": "x"})


def test_no_record_writes_nothing(tmp_path):
    base = tmp_path / "runs"
    proc = subprocess.run(CLI + ["run", "--duration-s", "0.3", "--no-record", "--json"], capture_output=True,
                          text=True, timeout=60, cwd=ROOT, env=dict(os.environ, ARCNN_HIL_RECORD_DIR=str(base)))
    assert proc.returncode == 0, proc.stderr
    assert "recording" not in json.loads(proc.stdout) and not base.exists()
    assert "record: off" in proc.stderr


def test_sim_out_writes_one_record_per_run(tmp_path, rig_cfg):
    from runtime.sim.runs import run_many

    out = tmp_path / "out"
    cfg = replace_path(replace_path(rig_cfg, "sim.steady_start_s", 0.25), "sim.duration_s", 0.5)
    cfg = replace_path(cfg, "record.dir", str(out))
    results = run_many(cfg, [("arcnn", 1), ("pid", 1)], "bus", 1)
    recs = [Record(p) for p in find_records(out)]
    assert [r.path.name for r in recs] == ["arcnn_case1", "pid_case1"]
    for res, rec in zip(results, recs):
        assert len(rec) == len(res.signals) == 500
        # The record's metrics are the run's (`sim --json`), its truth the run's signal table.
        assert rec.summary["steady_max_error_m"] == res.metrics["steady_max_error_m"]
        assert np.array_equal(rec.column("command_v"), res.column("command_v"))
        # error_m in float32 (7 digits), the sensor error to TRUTH_BITS significant bits
        true_e, e = rec.column("true_error_m"), res.column("error_m")
        se = np.abs(rec.column("sensor_error_m"))
        bound = 2.0 ** -23 * (np.abs(e) + se) + 2.0 ** -TRUTH_BITS * se + 1e-300
        assert np.all(np.abs(true_e - e) <= bound), np.max(np.abs(true_e - e) / bound)
        assert not np.array_equal(true_e, e)  # the sensor error is there (1 µm steps, noise)
        # the record says which columns are rounded, and they are: no more bits than it says
        bits = rec.meta["significant_bits"]
        assert bits["position_m"] == 36 and bits["sensor_error_m"] == TRUTH_BITS
        for name, n in bits.items():
            raw = rec.data[name]
            mant = 52 if raw.dtype.itemsize == 8 else 23
            low = raw.view(np.uint64 if raw.dtype.itemsize == 8 else np.uint32) & ((1 << (mant - n + 1)) - 1)
            assert not np.any(low), name
        assert rec.summary["record_files"]["signals"]["dropped"] == 0
        assert rec.summary["record_files"]["can"]["dropped"] == 0
        frames = rec.frames().frames
        assert len(frames) == rec.summary["record_files"]["can"]["frames_written"] >= 4 * 500
    # Again into the same directory: the runs' records are replaced, not added to.
    run_many(cfg, [("arcnn", 1)], "bus", 1)
    assert [p.name for p in find_records(out)] == ["arcnn_case1", "pid_case1"]


def test_a_record_config_loads_back_to_the_same_configuration(tmp_path, rig_cfg):
    from runtime.config.schema import to_dict
    from runtime.config.snapshot import copy_layout_files, record_config
    from runtime.record.dirs import RecordDir

    rec = RecordDir.create(tmp_path, "x", config=record_config(rig_cfg), version="test")
    copy_layout_files(rig_cfg, rec.path)
    back = load_config(rec.path / "config.yaml")
    a, b = to_dict(rig_cfg), to_dict(back)
    a.pop("source_path"), b.pop("source_path")
    assert b.pop("layout") == {"frames_path": "frames.yaml", "dbc_path": "arcnn-hil.dbc", "can_ids": {}}
    a.pop("layout")
    assert a == b
    # The copies are what the record decodes with, wherever the project's files go.
    assert layout_for(back).dbc_path == rec.path / "arcnn-hil.dbc"

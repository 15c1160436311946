"""Record directories (runtime/record/dirs.py): layout, config.yaml, segments, retention."""
from __future__ import annotations

import datetime
import json
import sys
import time
from pathlib import Path

import pytest

from runtime.config.schema import to_dict
from runtime.config.tree import load_config
from runtime.record.dirs import RecordDir, default_base, dir_size, enforce_retention, record_dirs

from conftest import CONFIGS

T0 = datetime.datetime(2026, 12, 16, 15, 30, 0).timestamp()  # local time, as the folder names


def test_create_makes_the_timestamped_layout(tmp_path, rig_cfg):
    rec = RecordDir.create(tmp_path / "runs", "control", config=to_dict(rig_cfg), version="1.2.3", now=T0)
    assert rec.path == tmp_path / "runs" / "2026-12-16T15-30-00_control"
    assert rec.can_log_path == rec.path / "can.blf" and rec.signal_log_path == rec.path / "signals.npy.xz"
    assert sorted(p.name for p in rec.path.iterdir()) == ["config.yaml", "summary.json"]
    summary = json.loads(rec.summary_path.read_text())
    assert summary["record"]["name"] == "control" and summary["record"]["version"] == "1.2.3"
    assert summary["record"]["segment"] == 0 and summary["record"]["can_log"] == "can.blf"
    # config.yaml is the resolved configuration: the project's loader reads it back as it was
    again = load_config(rec.config_path)
    assert to_dict(again) == {**to_dict(rig_cfg), "source_path": str(rec.config_path)}
    assert RecordDir.config_version(rec.path) == "1.2.3"


def test_default_name_collisions_and_checks(tmp_path):
    a = RecordDir.create(tmp_path, now=T0)
    b = RecordDir.create(tmp_path, now=T0)
    assert a.path.name == "2026-12-16T15-30-00_run" and b.path.name == "2026-12-16T15-30-00_run-2"
    c = RecordDir.create(tmp_path, "arcnn_case1", stamp=False, can_format=".log")
    assert c.path == tmp_path / "arcnn_case1" and c.can_log_path.name == "can.log"
    with pytest.raises(ValueError, match="record name"):
        RecordDir.create(tmp_path, "../escape")
    with pytest.raises(ValueError, match="CAN format"):
        RecordDir.create(tmp_path, "x", can_format="mf4")


def test_rotate_makes_the_next_segment_of_the_session(tmp_path):
    cfg = to_dict(load_config(CONFIGS / "emulated-rig.yaml"))
    first = RecordDir.create(tmp_path, "control", config=cfg, version="0.1.0", can_format="asc", now=T0)
    assert not first.rotation_due(600.0, now=T0 + 599.0) and first.rotation_due(600.0, now=T0 + 600.0)
    assert not first.rotation_due(None, now=T0 + 1e6)
    second = first.rotate("interval", now=T0 + 600.0, frames_lost=0)
    third = second.rotate("arming", now=T0 + 601.0)
    assert [r.path.name for r in (first, second, third)] == [
        "2026-12-16T15-30-00_control", "2026-12-16T15-40-00_control", "2026-12-16T15-40-01_control"]
    s1, s2, s3 = (json.loads(r.summary_path.read_text()) for r in (first, second, third))
    assert s1["frames_lost"] == 0 and "closed_unix" in s1["record"]
    assert s1["record"]["next"] == second.path.name and s2["record"]["previous"] == first.path.name
    assert (s2["record"]["segment"], s2["record"]["reason"]) == (1, "interval")
    assert (s3["record"]["segment"], s3["record"]["reason"]) == (2, "arming")
    assert len({s["record"]["session"] for s in (s1, s2, s3)}) == 1
    assert third.can_log_path.name == "can.asc"
    assert third.config_path.read_text().splitlines()[1:] == first.config_path.read_text().splitlines()[1:]


def fill(rec: RecordDir, nbytes: int) -> None:
    rec.signal_log_path.write_bytes(b"\0" * nbytes)


def test_retention_removes_oldest_first_and_reports_it(tmp_path):
    recs = [RecordDir.create(tmp_path, "control", now=T0 + 60.0 * i) for i in range(6)]
    for r in recs:
        fill(r, 10_000)
        r.close()  # finished runs' records (one still being written is never removed: below)
    foreign = tmp_path / "notes"  # not a record: counted, never removed
    foreign.mkdir()
    (foreign / "x.txt").write_bytes(b"\0" * 5_000)
    stray = tmp_path / "2026-01-01T00-00-00_empty"  # a record's name but no record files
    stray.mkdir()
    sizes = {r.path: dir_size(r.path) for r in recs}
    total = dir_size(tmp_path)
    limit = total - sizes[recs[1].path] - sizes[recs[2].path] - 1  # two are not enough: three go
    # the oldest is being written (kept): the next three oldest go instead
    removed = enforce_retention(tmp_path, limit, keep=[recs[0].path])
    assert [r.path for r in removed] == [recs[1].path, recs[2].path, recs[3].path]
    assert [r.bytes for r in removed] == [sizes[r.path] for r in removed]
    assert dir_size(tmp_path) <= limit
    assert record_dirs(tmp_path) == [recs[0].path, recs[4].path, recs[5].path]
    assert foreign.exists() and stray.exists()
    assert enforce_retention(tmp_path, limit) == []  # within the limit now
    assert enforce_retention(tmp_path, None) == [] and enforce_retention(tmp_path, 0) == []


def test_retention_cannot_go_below_what_it_may_not_touch(tmp_path):
    keep = RecordDir.create(tmp_path, "plant", now=T0)
    fill(keep, 50_000)
    old = RecordDir.create(tmp_path, "plant", now=T0 - 3600)
    fill(old, 1_000)
    old.close()
    removed = enforce_retention(tmp_path, 10_000, keep=[keep.path])
    assert [r.path for r in removed] == [old.path]
    assert keep.path.exists() and dir_size(tmp_path) > 10_000


def test_record_dirs_order_is_by_the_time_in_the_name(tmp_path):
    late = RecordDir.create(tmp_path, "a", now=T0 + 5)
    early = RecordDir.create(tmp_path, "z", now=T0)
    time.sleep(0.01)
    (early.path / "touched").write_text("x")  # a newer mtime does not make it younger
    assert record_dirs(tmp_path) == [early.path, late.path]
    assert record_dirs(tmp_path / "missing") == []


def test_default_base_is_the_systemd_state_directory():
    assert default_base("runs", env={}) == Path("runs")
    assert default_base("runs", env={"STATE_DIRECTORY": "/var/lib/arcnn-hil:/var/lib/other"}) == \
        Path("/var/lib/arcnn-hil/records")


def test_retention_leaves_a_record_another_live_daemon_is_writing(tmp_path):
    """Two daemons given one record base (``control`` and ``plant`` with the same ``--record``): one's
    retention never removes the other's open record while that daemon lives; a killed daemon's open
    record, a closed one, a recovered one and one from before owners were recorded all may go."""
    import subprocess

    from runtime.record.dirs import being_written, process_identity

    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    try:
        def record(i, owner=None, closed=False, recovered=False, drop_owner=False):
            r = RecordDir.create(tmp_path, "control", now=T0 + 60.0 * i)
            fill(r, 10_000)
            meta = json.loads(r.summary_path.read_text())["record"]
            if owner is not None:
                meta["owner"] = owner
            if drop_owner:
                del meta["owner"]
            if recovered:
                meta["recovered"] = {"from": ".staging-x-1"}
            r.summary.data["record"] = meta
            r.summary.write()
            if closed:
                r.close()
            return r.path

        others = record(0, owner=process_identity(live.pid))        # another daemon, alive: kept
        killed = record(1, owner={**process_identity(), "pid": dead.pid})  # its pid is gone
        done = record(2, owner=process_identity(live.pid), closed=True)
        salvaged = record(3, owner=process_identity(live.pid), recovered=True)
        legacy = record(4, drop_owner=True)
        mine = record(5)                                             # this process's open one
        assert being_written(others) and being_written(mine)
        assert not any(being_written(p) for p in (killed, done, salvaged, legacy))
        removed = enforce_retention(tmp_path, 1, keep=[])
        assert [r.path for r in removed] == [killed, done, salvaged, legacy]
        assert record_dirs(tmp_path) == [others, mine]
    finally:
        live.kill()
        live.wait()
    # Once that daemon is gone, its record is an ordinary killed run's.
    assert not being_written(others)
    assert [r.path for r in enforce_retention(tmp_path, 1, keep=[mine])] == [others]

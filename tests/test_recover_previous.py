"""sweep_staging's recovery when the segment before the recovered one has a damaged summary.json.

The recovered segment is linked from its predecessor (``record.next``) as a
rotation would have done; a predecessor whose summary.json is not a JSON
object is left as it is.  Before runtime/record/dirs.py read it through
read_summary(), a summary.json holding a JSON list of non-pairs (``[1]``)
raised TypeError out of ``Summary(prev, Summary.read(prev))`` -- out of
sweep_staging, hence out of a daemon's start-up (LoopRecording._sweep
catches OSError only).
"""
from __future__ import annotations

import json
import subprocess

from runtime.record.dirs import process_identity, sweep_staging, write_staging_owner


def _dead_identity():
    child = subprocess.Popen(["true"])
    child.wait()  # reaped: no process has its pid
    return dict(process_identity(), pid=child.pid)


def _staging_with_data(base, previous):
    d = base / ".staging-dddd-1"
    d.mkdir()
    write_staging_owner(d, {"session": "dddd", "segment": 1, "name": "control", "previous": previous},
                        _dead_identity())
    (d / "can.blf").write_bytes(b"x" * 64)  # a frame's worth: the folder holds data
    return d


def test_recovery_next_to_a_predecessor_whose_summary_is_a_json_list(tmp_path):
    prev = tmp_path / "2026-01-01T00-00-00_control"
    prev.mkdir()
    (prev / "summary.json").write_text("[1]\n")
    _staging_with_data(tmp_path, prev.name)
    swept = sweep_staging(tmp_path)
    assert [s.action for s in swept] == ["recovered"]
    assert swept[0].record.is_dir()
    assert (prev / "summary.json").read_text() == "[1]\n"  # not a summary: left untouched


def test_recovery_names_itself_in_its_predecessor(tmp_path):
    prev = tmp_path / "2026-01-01T00-00-00_control"
    prev.mkdir()
    (prev / "summary.json").write_text(json.dumps({"record": {"session": "dddd", "segment": 0}}))
    _staging_with_data(tmp_path, prev.name)
    swept = sweep_staging(tmp_path)
    assert [s.action for s in swept] == ["recovered"]
    meta = json.loads((prev / "summary.json").read_text())["record"]
    assert meta["next"] == swept[0].record.name and meta["segment"] == 0

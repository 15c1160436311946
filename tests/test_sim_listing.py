"""`sim --out DIR` into a DIR that holds runs of an earlier invocation: DIR/summary.json lists them all.

A partial rerun (first ``--controller all --case all``, then ``--controller
pid --case 1``) replaces only its own runs' records; the listing
(runtime/sim/record.py ``write_listing``) keeps every run whose record is in
DIR, the rerun ones replaced in place, each saying which invocation wrote it.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from runtime.record.signals import write_json_atomic
from runtime.sim.record import find_records, invocation_info, merged_listing, write_listing
from runtime.sim.report import JSON_KEYS, json_records

from conftest import ROOT, replace_path


@pytest.fixture
def short_cfg(tmp_path, rig_cfg):
    cfg = replace_path(replace_path(rig_cfg, "sim.steady_start_s", 0.25), "sim.duration_s", 0.5)
    return replace_path(cfg, "record.dir", str(tmp_path / "out"))


def _sim(cfg, runs):
    """What `sim --out` does: the runs (their records), then DIR/summary.json."""
    from runtime.sim.runs import run_many

    return json_records([r.metrics for r in run_many(cfg, runs, "bus", 1)])


def _session(out, name):
    return json.loads((out / name / "summary.json").read_text())["record"]["session"]


def test_a_partial_rerun_keeps_the_other_runs_and_says_which_invocation_wrote_each(short_cfg, tmp_path):
    out = tmp_path / "out"
    first_inv, second_inv = invocation_info(["sim", "first"]), invocation_info(["sim", "second"])
    first = _sim(short_cfg, [("arcnn", 1), ("pid", 1), ("arcnn", 2)])
    write_listing(out, first, JSON_KEYS, first_inv)
    listed = json.loads((out / "summary.json").read_text())
    assert [{k: e[k] for k in JSON_KEYS} for e in listed] == first  # a first run: what sim --json printed
    assert [e["record"] for e in listed] == ["arcnn_case1", "pid_case1", "arcnn_case2"]
    old_sessions = {e["record"]: _session(out, e["record"]) for e in listed}

    second = _sim(short_cfg, [("pid", 1)])  # the partial rerun
    _, left_out = write_listing(out, second, JSON_KEYS, second_inv)
    assert left_out == []
    listed = json.loads((out / "summary.json").read_text())
    # Every run whose record is in DIR, once, in the first listing's order, the rerun in its place.
    assert [e["record"] for e in listed] == ["arcnn_case1", "pid_case1", "arcnn_case2"]
    assert sorted(e["record"] for e in listed) == sorted(p.name for p in find_records(out))
    by = {e["record"]: e for e in listed}
    assert by["pid_case1"]["invocation"] == second_inv
    assert {k: by["pid_case1"][k] for k in JSON_KEYS} == second[0]
    assert by["pid_case1"]["record_session"] == _session(out, "pid_case1") != old_sessions["pid_case1"]
    for name, old in (("arcnn_case1", first[0]), ("arcnn_case2", first[2])):
        assert by[name]["invocation"] == first_inv
        assert {k: by[name][k] for k in JSON_KEYS} == old
        assert by[name]["record_session"] == _session(out, name) == old_sessions[name]
    for e in listed:  # the published keys first, as sim --json has them; the added ones after
        assert tuple(e)[:len(JSON_KEYS)] == JSON_KEYS
        assert {"record", "record_session", "record_created", "invocation"} <= set(e)


def test_an_older_listing_or_a_replaced_record_is_read_from_the_records(short_cfg, tmp_path):
    out = tmp_path / "out"
    first = _sim(short_cfg, [("arcnn", 1), ("pid", 1), ("arc", 1)])
    write_json_atomic(out / "summary.json", first)  # as the code before wrote it: no "record" keys
    shutil.rmtree(out / "arc_case1")  # a record removed by hand is no longer listed
    second = _sim(short_cfg, [("pid", 1)])
    listed, left_out = merged_listing(out, second, JSON_KEYS)
    assert [e["record"] for e in listed] == ["arcnn_case1", "pid_case1"] and left_out == []
    arcnn = listed[0]
    assert {k: arcnn[k] for k in JSON_KEYS} == first[0]  # the record's own summary holds the same figures
    assert arcnn["invocation"] is None and arcnn["record_session"] == _session(out, "arcnn_case1")

    # A listing entry that no longer describes its record (replaced by a run that was killed
    # before the listing was written) is not trusted: a record that was not closed is left out.
    write_listing(out, second, JSON_KEYS, invocation_info(["x"]))
    s = json.loads((out / "arcnn_case1" / "summary.json").read_text())
    s["record"]["session"] = "another"
    del s["record"]["closed_unix"]
    (out / "arcnn_case1" / "summary.json").write_text(json.dumps(s))
    listed, left_out = merged_listing(out, [], JSON_KEYS)
    assert [e["record"] for e in listed] == ["pid_case1"]
    assert len(left_out) == 1 and "arcnn_case1" in left_out[0] and "not closed" in left_out[0]


def test_sim_out_twice_lists_both_invocations_runs(tmp_path):
    out = tmp_path / "out"
    cli = [sys.executable, "-m", "runtime.cli", "sim", "--duration-s", "0.5", "--out", str(out), "--no-report",
           "-q", "--jobs", "1"]
    for args in (["--controller", "arcnn,pid", "--case", "1"], ["--controller", "pid", "--case", "1"]):
        proc = subprocess.run(cli + args, capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert proc.returncode == 0, proc.stderr[-2000:]
    listed = json.loads((out / "summary.json").read_text())
    assert [(e["controller"], e["case"]) for e in listed] == [("arcnn", 1), ("pid", 1)]


@pytest.mark.parametrize("occupy", ["listing is a directory", "listing is a dangling link", "run name is a file",
                                    "run name is a foreign directory"])
def test_sim_out_refuses_what_it_could_not_write_before_the_runs(tmp_path, capsys, occupy):
    """Found from outside: `sim --out DIR` with DIR/summary.json a directory ran every run, then ended in a
    traceback; with DIR/arc_case1 a file, the run's record went to arc_case1-2 and the listing named
    the file.  Both are refused in one line, exit 2, before any run (no record is written)."""
    from runtime.app import EXIT_CONFIG
    from runtime.cli import main

    out = tmp_path / "out"
    out.mkdir()
    if occupy == "listing is a directory":
        (out / "summary.json").mkdir()
    elif occupy == "listing is a dangling link":
        (out / "summary.json").symlink_to(tmp_path / "nowhere")
    elif occupy == "run name is a file":
        (out / "arc_case1").write_text("notes\n")
    else:
        (out / "arc_case1").mkdir()
        (out / "arc_case1" / "notes.txt").write_text("mine\n")
    before = sorted(p.name for p in out.iterdir())
    code = main(["sim", "--controller", "arc,pid", "--case", "1", "--duration-s", "0.3", "--out", str(out),
                 "--no-report", "-q", "--jobs", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_CONFIG
    assert len(err) == 1 and "--out" in err[0] and ("summary.json" in err[0] or "arc_case1" in err[0]), err
    assert sorted(p.name for p in out.iterdir()) == before  # nothing was run or written

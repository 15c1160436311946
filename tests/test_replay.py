"""`arcnn-hil replay`: lockstep records bit for bit, real-time records, a changed gain, tampering, segments."""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from runtime.app import EXIT_CHECK, EXIT_CONFIG, EXIT_OK
from runtime.cli import main
from runtime.record.reader import read_records
from runtime.record.signals import SignalWriter
from runtime.sim.lockstep import simulate_over_bus
from runtime.sim.record import Record, find_records
from runtime.sim.replay import ReplayLink, replay
from runtime.sim.runs import run_many

from conftest import ROOT, replace_path


def short(cfg, seconds):
    return replace_path(replace_path(cfg, "sim.steady_start_s", seconds / 2), "sim.duration_s", seconds)


@pytest.fixture(scope="module")
def sim_records(tmp_path_factory, rig_cfg):
    out = tmp_path_factory.mktemp("sim")
    cfg = replace_path(short(rig_cfg, 1.0), "record.dir", str(out))
    results = run_many(cfg, [("arcnn", 3), ("pid", 3)], "bus", 1)
    return out, cfg, {r.controller: r for r in results}


@pytest.fixture(scope="module")
def rt_record(rt_run):
    return rt_run[0]


def test_a_lockstep_record_replays_bit_for_bit(sim_records, capsys):
    out, _, _ = sim_records
    for name in ("arcnn", "pid"):
        res = replay(out / f"{name}_case3")
        assert res["match"] and res["exact"] and res["kind"] == "lockstep"
        assert res["bit_identical_cycles"] == res["cycles"] == 1000
        assert res["valve_frames_differing"] == 0 and res["tape_misaligned"] == 0 and res["stepped_differing"] == 0
    assert main(["replay", str(out / "arcnn_case3")]) == EXIT_OK
    assert "MATCH: 1000/1000 commands bit-identical" in capsys.readouterr().out


def test_a_changed_gain_diverges_where_the_closed_loop_would(sim_records, capsys):
    """The first divergence is the first cycle at which the gain changes the command: in closed loop the
    same gain change leaves every command before that cycle unchanged (same measurements), so the
    closed-loop run with the changed gain finds the same cycle independently."""
    out, cfg, results = sim_records
    res = replay(out / "arcnn_case3", overrides=["controllers.arcnn.k1=300"])
    assert not res["match"]
    first = res["first_divergence"]
    changed = simulate_over_bus(replace_path(replace_path(cfg, "controllers.arcnn.k1", 300.0), "record.dir", ""),
                                "arcnn", 3)
    u0, u1 = results["arcnn"].column("command_v"), changed.column("command_v")
    k0 = int(np.flatnonzero(u0 != u1)[0])
    assert first["cycle"] == k0 and first["row"] == k0
    assert first["recorded_v"] == u0[k0] and first["replayed_v"] == u1[k0]
    assert first["t_s"] == pytest.approx(k0 * 1e-3)
    rc = main(["replay", str(out / "arcnn_case3"), "--gain", "controllers.arcnn.k1=300"])
    text = capsys.readouterr().out
    assert rc == EXIT_CHECK
    assert f"DIVERGED at cycle {k0} " in text
    # A key the controller does not read changes nothing (the verdict can tell the two apart).
    assert replay(out / "arcnn_case3", overrides=["controllers.pid.kp=999"])["match"]
    assert main(["replay", str(out / "pid_case3"), "--gain", "controllers.pid.kp=201"]) == EXIT_CHECK


def test_one_ulp_in_one_recorded_command_is_found(sim_records, tmp_path):
    out, _, _ = sim_records
    rec = tmp_path / "arcnn_case3"
    shutil.copytree(out / "arcnn_case3", rec)
    rows = read_records(rec / "signals.npy.xz").records.copy()
    k = 517
    original = float(rows["command_v"][k])
    rows["command_v"][k] = np.nextafter(original, np.inf)
    names = rows.dtype.names
    with SignalWriter(rec / "signals.npy.xz", names, [rows.dtype[n].str.lstrip("<|") for n in names]) as w:
        for r in rows.tolist():
            assert w.put(r)
    res = replay(rec)
    assert not res["match"] and res["divergent_cycles"] == 1
    d = res["first_divergence"]
    assert d["row"] == k and d["replayed_v"] == original and d["recorded_v"] == np.nextafter(original, np.inf)
    # A real-time tolerance would let it through: the lockstep verdict is the strict one.
    assert replay(rec, atol_v=1e-9)["match"]


def test_a_real_time_record_replays(rt_record, capsys):
    res = replay(rt_record)
    assert res["kind"] == "real-time" and not res["exact"]
    assert res["match"], res
    # Same code, same inputs, same machine: exact in fact, within the tolerance by rule.
    assert res["bit_identical_cycles"] == res["cycles"] == len(Record(rt_record))
    assert res["stepped_differing"] == 0 and res["tape_misaligned"] == 0
    assert main(["replay", str(rt_record), "--gain", "controllers.arcnn.k2=500"]) == EXIT_CHECK
    assert "DIVERGED at cycle" in capsys.readouterr().out
    other = replay(rt_record, controller="pid")
    assert not other["match"] and other["controller"] == "pid"


def test_replay_follows_segments_back_to_the_arming(tmp_path):
    base = tmp_path / "runs"
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "run", "--duration-s", "2.5", "--record", str(base),
                           "--set", "record.segment_minutes=0.015"], capture_output=True, text=True, timeout=120,
                          cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    segs = find_records(base)
    reasons = [json.loads((s / "summary.json").read_text())["record"]["reason"] for s in segs]
    assert reasons[0] == "start" and len(segs) >= 2 and set(reasons[1:]) == {"interval"}, reasons
    last = segs[-1]
    res = replay(last)
    assert res["segments"] == [s.name for s in segs]
    assert res["match"] and res["cycles"] == sum(len(Record(s)) for s in segs)
    # A segment recovered from a killed daemon's staging folder does not know why it was cut: it is
    # followed back the same way (runtime/record/dirs.py marks it reason "recovered").
    _mark_recovered(last)
    res = replay(last)
    assert res["segments"] == [s.name for s in segs] and res["match"], res
    # ... and replayed alone when its predecessor is gone and its first row is unarmed.
    alone = tmp_path / "alone" / segs[0].name
    shutil.copytree(segs[0], alone)
    _mark_recovered(alone, previous="2026-01-01T00-00-00_gone")
    assert read_records(alone / "signals.npy.xz").records["state"][0] != 3
    res = replay(alone)
    assert res["segments"] == [alone.name] and res["match"], res
    shutil.rmtree(segs[0])
    assert main(["replay", str(last)]) == EXIT_CONFIG  # its start is gone: said, not guessed
    if len(segs) > 2:
        shutil.rmtree(segs[-2])
        assert main(["replay", str(last)]) == EXIT_CONFIG  # recovered, begins armed, predecessor gone


def _mark_recovered(seg: Path, **record) -> None:
    summary = json.loads((seg / "summary.json").read_text())
    summary["record"].update(reason="recovered", **record)
    (seg / "summary.json").write_text(json.dumps(summary))


def test_a_direct_record_has_nothing_to_replay(tmp_path, rig_cfg, capsys):
    cfg = replace_path(short(rig_cfg, 0.2), "record.dir", str(tmp_path))
    run_many(cfg, [("arc", 1)], "direct", 1)
    assert Record(tmp_path / "arc_case1").transport == "direct"
    assert main(["replay", str(tmp_path / "arc_case1")]) == EXIT_CONFIG
    assert "no CAN log" in capsys.readouterr().err


def test_the_tape_link_hands_out_what_the_rig_received_then_nothing():
    tape = [(True, 0x181, b"a", 10), (True, 0x182, b"b", 11), (False, 0x201, b"v", 12), (True, 0x181, b"c", 13)]
    link = ReplayLink(tape, 0x201)
    assert link.recv(0.5) == (0x181, b"a", 10) and link.recv(0.0) == (0x182, b"b", 11)
    assert link.recv(0.0) is None  # the rig sent next: its wait ended here
    assert link.clock_ns() == 11
    link.send(0x201, b"w")
    assert link.sent == [(0x201, b"w", b"v")] and not link.misaligned
    link.send(0x080, b"s")  # the tape holds a receipt here: the replayed node left the recorded sequence
    assert link.misaligned and link.misaligned[0][:2] == (3, 0x080)


def test_each_re_arming_segment_replays_on_its_own(tmp_path):
    """A tracking limit that trips at once, reset by SIGUSR1 again and again: every re-arming starts a
    segment that holds its arming, and each replays alone, bit for bit."""
    import os
    import signal
    import time

    base = tmp_path / "runs"
    proc = subprocess.Popen([sys.executable, "-m", "runtime.cli", "run", "--duration-s", "3", "--record", str(base),
                             "--set", "supervisor.tracking_error_limit_m=1e-7"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        time.sleep(1.0)
        for _ in range(3):
            proc.send_signal(signal.SIGUSR1)  # fault reset: the supervisor re-arms, trips again
            time.sleep(0.5)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err[-2000:]
    segs = find_records(base)
    reasons = [json.loads((s / "summary.json").read_text())["record"]["reason"] for s in segs]
    assert reasons[0] == "start" and reasons.count("arming") >= 2, (reasons, err[-3000:])
    last_state = None
    for s, reason in zip(segs, reasons):
        rows = read_records(s / "signals.npy.xz").records
        if reason == "arming":
            # The cut falls before the cycle that arms: the previous segment ends unarmed, this one
            # holds the arming (its first row, or a few cycles in).
            assert last_state != 3 and (rows["state"] == 3).any()
            first_armed = int(np.flatnonzero(rows["state"] == 3)[0])
            assert rows["stepped"][first_armed] == 1 and not (rows["state"][:first_armed] == 3).any()
        last_state = int(rows["state"][-1])
        res = replay(s)
        assert res["segments"] == [s.name] and res["match"], res
    # A recovered segment whose predecessor is gone replays alone when its first row is unarmed (it
    # holds its arming, as an "arming" cut's does); one whose first row is armed may begin mid-run
    # (its cut reason is lost) and is refused, said, not guessed.
    i = reasons.index("arming", 1)
    _mark_recovered(segs[i])
    shutil.rmtree(segs[i - 1])
    if read_records(segs[i] / "signals.npy.xz").records["state"][0] == 3:
        assert main(["replay", str(segs[i])]) == EXIT_CONFIG
    else:
        res = replay(segs[i])
        assert res["segments"] == [segs[i].name] and res["match"], res


# --------------------------------------------------------------------------------------
# Damaged records: one line naming the file, exit 2; a cut CAN log replays its prefix and says so


def _copy(sim_records, tmp_path, name="arcnn_case3") -> Path:
    dst = tmp_path / name
    shutil.copytree(sim_records[0] / name, dst)
    return dst


def _one_line_error(capsys, *names) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for n in names:
        assert n in err, err
    return err


@pytest.mark.parametrize("damage", ["dbc-cut", "frames-not-utf8", "dbc-missing", "frames-fifo"])
def test_a_damaged_layout_copy_is_one_line_and_exit_2(sim_records, tmp_path, capsys, damage):
    """The record's frame layout is its own copies: a damaged one is refused (it was a LayoutError
    traceback, a FIFO hung the replay, a missing copy silently fell back to the project's DBC)."""
    rec = _copy(sim_records, tmp_path)
    dbc, frames = rec / "arcnn-hil.dbc", rec / "frames.yaml"
    if damage == "dbc-cut":
        dbc.write_bytes(dbc.read_bytes()[: dbc.stat().st_size // 2])
        name = "arcnn-hil.dbc"
    elif damage == "frames-not-utf8":
        raw = bytearray(frames.read_bytes())
        raw[len(raw) // 2] = 0xE3
        frames.write_bytes(bytes(raw))
        name = "frames.yaml"
    elif damage == "dbc-missing":
        dbc.unlink()
        name = "arcnn-hil.dbc"
    else:
        frames.unlink()
        os.mkfifo(frames)
        name = "frames.yaml"
    assert main(["replay", str(rec)]) == EXIT_CONFIG
    _one_line_error(capsys, name)


def test_a_damaged_summary_is_refused_or_said(sim_records, tmp_path, capsys):
    rec = _copy(sim_records, tmp_path)
    summary = rec / "summary.json"
    good = json.loads(summary.read_text())
    summary.write_text(summary.read_text()[:200])
    assert main(["replay", str(rec)]) == EXIT_CONFIG
    _one_line_error(capsys, "summary.json", "not valid JSON")
    summary.write_text(json.dumps(dict(good, controller="nosuch")))
    assert main(["replay", str(rec)]) == EXIT_CONFIG
    _one_line_error(capsys, "summary.json", "nosuch")
    # A value of the wrong type is ignored and said (it was int('x'): a traceback).
    summary.write_text(json.dumps(dict(good, recording={"frames_dropped": "x"})))
    assert main(["replay", str(rec)]) == EXIT_OK
    assert "recording.frames_dropped is str" in capsys.readouterr().out


def test_a_cut_can_log_replays_its_prefix_and_says_so(sim_records, tmp_path, capsys):
    rec = _copy(sim_records, tmp_path)
    blf = rec / "can.blf"
    blf.write_bytes(blf.read_bytes()[: blf.stat().st_size // 2])
    assert main(["replay", str(rec)]) == EXIT_OK
    out = capsys.readouterr().out
    m = re.search(r"replayed the first (\d+) of the 1000 recorded cycles", out)
    assert m and 0 < int(m.group(1)) < 1000, out
    assert re.search(r"can\.blf: \d+ of the \d+ frames the run wrote are there", out), out


def test_a_signal_log_without_a_complete_row_names_the_file(sim_records, tmp_path, capsys):
    rec = _copy(sim_records, tmp_path)
    sig = rec / "signals.npy.xz"
    raw = sig.read_bytes()
    sig.write_bytes(raw[:-1])  # the last stream loses its footer: every stream of this record is short
    log = read_records(sig)
    assert log.torn_bytes > 0
    if len(log.records) == 0:
        assert main(["replay", str(rec)]) == EXIT_CONFIG
        _one_line_error(capsys, "signals.npy.xz", "torn or corrupt")
    else:  # several streams: the prefix replays, and the torn rest is said
        assert main(["replay", str(rec)]) == EXIT_OK
        assert "signals.npy.xz" in capsys.readouterr().out
    sig.write_bytes(b"")
    assert main(["replay", str(rec)]) == EXIT_CONFIG
    _one_line_error(capsys, "signals.npy.xz")


def test_replay_of_a_sim_out_folder_names_a_record_in_it(sim_records, capsys):
    assert main(["replay", str(sim_records[0])]) == EXIT_CONFIG
    _one_line_error(capsys, "a directory of 2 run records")


def test_a_plant_record_is_not_replayed_as_a_controller(sim_records, tmp_path, capsys):
    """It said "the summary names no controller; pass --controller", and with one: no column 'cycle'."""
    rec = _copy(sim_records, tmp_path)
    s = json.loads((rec / "summary.json").read_text())
    s["record"]["role"] = "plant"
    (rec / "summary.json").write_text(json.dumps(s))
    assert main(["replay", str(rec), "--controller", "arcnn"]) == EXIT_CONFIG
    _one_line_error(capsys, "a plant record")

"""Staging folders of killed daemons (runtime/record/dirs.py sweep_staging, runtime/rt/recording.py).

A daemon opens its next segment's writers in ``.staging-*`` ahead of time; one
killed by SIGKILL leaves that folder behind.  Each names its owner (pid, start
time, boot id, pid namespace, machine); the next daemon on the same base
recovers a dead owner's folder that holds data as a record marked
``recovered``, removes an empty one, and leaves every other alone.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from runtime.config.tree import load_config
from runtime.record.dirs import (OWNER_NAME, STAGED_CONFIG_NAME, owner_state, process_identity, record_dirs,
                                 staging_dirs, sweep_staging, write_staging_owner)
from runtime.rt.recording import LoopRecording
from runtime.sim.record import Record, find_records

from conftest import CONFIGS, ROOT, reaped

CLI = [sys.executable, "-m", "runtime.cli"]


def small_cfg(**record):
    cfg = load_config(CONFIGS / "emulated-rig.yaml")
    return dataclasses.replace(cfg, record=dataclasses.replace(cfg.record, **record))


# --------------------------------------------------------------------------------------
# The owner check


def test_owner_alive_is_this_process():
    me = process_identity()
    assert me["pid"] == os.getpid() and isinstance(me["start_time"], int) and me["boot_id"]
    state, why = owner_state(me, me)
    assert state == "alive", why


def test_owner_dead_pid_is_dead():
    child = subprocess.Popen(["true"])
    child.wait()  # reaped: no process has its pid (unless the kernel gave it to another, also "dead")
    owner = dict(process_identity(), pid=child.pid)
    state, why = owner_state(owner)
    assert state == "dead", why


def test_owner_zombie_is_dead():
    child = subprocess.Popen(["true"])
    try:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:  # exited, not yet reaped
            with open(f"/proc/{child.pid}/stat", "rb") as fh:
                if fh.read().rsplit(b")", 1)[1].split()[0] == b"Z":
                    break
            time.sleep(0.01)
        owner = process_identity(child.pid)
        assert owner["start_time"] is not None
        state, why = owner_state(owner)
        assert state == "dead" and "zombie" in why, why
    finally:
        child.wait()


def test_owner_reused_pid_with_another_start_time_is_dead():
    me = process_identity()
    owner = dict(me, start_time=me["start_time"] - 1)  # the pid of a process that started at another time
    state, why = owner_state(owner, me)
    assert state == "dead" and "another process" in why, why


def test_owner_of_another_boot_is_dead_on_the_same_machine_and_unknown_on_another():
    me = process_identity()
    other_boot = dict(me, boot_id="00000000-0000-0000-0000-000000000000")
    state, why = owner_state(other_boot, me)
    assert state == "dead" and "earlier boot" in why, why
    # A folder on a shared file system, made on another machine: its processes are not ours to see.
    other_machine = dict(other_boot, machine="f" * 32, host="elsewhere")
    assert owner_state(other_machine, me)[0] == "unknown"
    # The same boot, but on another machine by its id: never declared dead.
    assert owner_state(dict(me, machine="f" * 32, pid=1), me)[0] == "unknown"


def test_owner_of_another_pid_namespace_or_without_fields_is_unknown():
    me = process_identity()
    assert owner_state(dict(me, pid_ns="pid:[1]", pid=1), me)[0] == "unknown"
    assert owner_state({}, me)[0] == "unknown"
    assert owner_state({"pid": "12", "start_time": 5}, me)[0] == "unknown"


# --------------------------------------------------------------------------------------
# The sweep, on folders made by hand


def _dead_identity():
    child = subprocess.Popen(["true"])
    child.wait()
    return dict(process_identity(), pid=child.pid)


def test_sweep_removes_empty_dead_leaves_live_and_ownerless(tmp_path):
    empty_dead = tmp_path / ".staging-aaaa-1"
    empty_dead.mkdir()
    write_staging_owner(empty_dead, {"session": "aaaa", "segment": 1, "name": "control"}, _dead_identity())
    (empty_dead / "signals.npy.xz").write_bytes(b"")  # a writer killed before its header
    (empty_dead / "can.blf").write_bytes(b"")  # the CAN writer writes nothing before its first frame
    live = tmp_path / ".staging-bbbb-1"
    live.mkdir()
    write_staging_owner(live, {"session": "bbbb"})
    (live / "signals.npy.xz").write_bytes(b"x" * 100)
    ownerless = tmp_path / ".staging-cccc-1"
    ownerless.mkdir()
    (ownerless / "signals.npy.xz").write_bytes(b"x" * 100)
    swept = {s.path.name: s for s in sweep_staging(tmp_path)}
    assert swept[empty_dead.name].action == "removed" and not empty_dead.exists()
    assert swept[live.name].action == "left" and "alive" in swept[live.name].why
    assert swept[ownerless.name].action == "left" and "no owner file" in swept[ownerless.name].why
    assert live.exists() and ownerless.exists()
    assert (live / "signals.npy.xz").read_bytes() == b"x" * 100 and (ownerless / "signals.npy.xz").stat().st_size == 100
    assert find_records(tmp_path) == [] and record_dirs(tmp_path) == []


# --------------------------------------------------------------------------------------
# A real process, killed


_CHILD = textwrap.dedent(r"""
    import dataclasses, sys, time
    from pathlib import Path
    from runtime.config.tree import load_config
    from runtime.rt.recording import LoopRecording

    base = Path(sys.argv[1])
    cfg = load_config(Path(sys.argv[2]))
    cfg = dataclasses.replace(cfg, record=dataclasses.replace(cfg.record, segment_minutes=1.0, retention_mb=0.0,
                                                              flush_interval_s=0.05))
    # One daemon's recording killed between the loop's switch to the spare and its naming ...
    rec = LoopRecording(cfg, base, "control", ("k", "state"), ("i8", "u1"), name="control-killed",
                        info={"controller": "arcnn"})
    for k in range(100):
        rec.put((k, 1))
    rec.rotate_requested = True
    rec.before_cycle()  # the loop switched: the rows from here go to the staging folder
    staged = rec.active.folder
    # ... and one killed with its spare still empty.
    idle = LoopRecording(cfg, base / "other", "plant", ("k",), ("i8",), name="plant-killed")
    k = 100
    while rec.active.signals.rows_written < 500:
        rec.put((k, 1))
        k += 1
        time.sleep(0.0005)
    print(staged, idle.spare.folder, k, flush=True)
    while True:
        rec.put((k, 1))  # rows the writer thread may not have flushed: lost with the kill, as they would be
        k += 1
        time.sleep(0.001)
""")


def test_a_killed_daemons_staging_folder_is_recovered_or_removed_at_the_next_start(tmp_path, caplog):
    caplog.set_level(logging.DEBUG, logger="arcnn-hil")
    base = tmp_path / "records"
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(base), str(CONFIGS / "emulated-rig.yaml")],
                             cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    with reaped(child):
        line = child.stdout.readline()
        assert line, child.stderr.read()[-3000:]
        staged, idle_spare, k_flushed = line.split()
        staged, idle_spare, k_flushed = Path(staged), Path(idle_spare), int(k_flushed)
        os.kill(child.pid, signal.SIGKILL)
        child.communicate(timeout=10)
    assert child.returncode == -signal.SIGKILL
    # What the old code left behind for ever: two staging folders, one with the live segment's rows.
    assert staged.is_dir() and staged.parent == base and (staged / OWNER_NAME).is_file()
    assert (staged / STAGED_CONFIG_NAME).is_file()
    assert idle_spare.is_dir()
    assert find_records(base) and all(not p.name.startswith(".") for p in find_records(base))
    (first,) = record_dirs(base)
    first_meta = json.loads((first / "summary.json").read_text())["record"]
    assert first_meta.get("next") is None  # never named its successor

    cfg = small_cfg(segment_minutes=1.0, retention_mb=0.0)
    for where in (base, base / "other"):  # the next daemon on each base, at its start
        LoopRecording(cfg, where, "control", ("k",), ("i8",), name="next").close({})
    assert staging_dirs(base) == [] and staging_dirs(base / "other") == []
    msgs = [r.getMessage() for r in caplog.records]
    assert any(staged.name in m and "recovered as" in m for m in msgs), msgs
    assert any(idle_spare.name in m and "removed" in m and "empty staging folder" in m for m in msgs), msgs

    recs = record_dirs(base)
    assert len(recs) == 3, recs  # the killed one's first segment, its recovered one, the next daemon's
    (recovered,) = [p for p in recs if json.loads((p / "summary.json").read_text())["record"].get("recovered")]
    meta = json.loads((recovered / "summary.json").read_text())["record"]
    assert meta["session"] == first_meta["session"] and meta["segment"] == 1 and meta["previous"] == first.name
    assert meta["reason"] == "recovered" and meta["incomplete"] is True and meta["role"] == "control"
    assert meta["controller"] == "arcnn" and meta["columns"] == ["k", "state"]
    assert meta["recovered"]["from"] == staged.name and meta["recovered"]["owner"]["pid"] == child.pid
    assert json.loads((first / "summary.json").read_text())["record"]["next"] == recovered.name
    assert re.search(r"_control-killed(-\d+)?$", recovered.name), recovered.name  # -2: in the same second
    # It reads as any killed record does, and says where it came from.
    rec = Record(recovered)
    k = rec.column("k").astype(int)
    assert len(k) >= 400 and np.array_equal(k, np.arange(100, 100 + len(k)))  # every row flushed, in order
    assert any("recovered from" in p for p in rec.problems), rec.problems
    assert any("was not closed" in p for p in rec.problems), rec.problems
    load_config(recovered / "config.yaml")
    assert {"frames.yaml", "arcnn-hil.dbc"} <= {p.name for p in recovered.iterdir()}
    assert not (recovered / OWNER_NAME).exists() and not (recovered / STAGED_CONFIG_NAME).exists()
    first_k = Record(first).column("k").astype(int)
    assert np.array_equal(first_k, np.arange(100))  # the segment before holds the rest, nothing twice


def test_an_old_staging_folder_without_owner_is_left_and_said(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="arcnn-hil")
    old = tmp_path / ".staging-0123456789ab-1"
    old.mkdir()
    (old / "signals.npy.xz").write_bytes(b"rows of an old version")
    rec = LoopRecording(small_cfg(retention_mb=0.0), tmp_path, "control", ("k",), ("i8",), name="next")
    rec.close({})
    assert (old / "signals.npy.xz").read_bytes() == b"rows of an old version"
    assert any(old.name in r.getMessage() and "left alone" in r.getMessage() and r.levelno == logging.WARNING
               for r in caplog.records)


_KILL_RUN = r"""
import sys
from runtime.cli import main
sys.exit(main(["run", "--record", sys.argv[1]]))
"""


def test_a_sigkilled_run_daemon_leaves_no_staging_folder_after_the_next_start(tmp_path):
    base = tmp_path / "runs"
    child = subprocess.Popen([sys.executable, "-c", _KILL_RUN, str(base)], cwd=ROOT, stderr=subprocess.DEVNULL)
    with reaped(child):
        deadline = time.monotonic() + 30
        while not (find_records(base) and staging_dirs(base)) and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.0)
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
    (left,) = staging_dirs(base)  # the spare segment, opened ahead, never switched to
    killed = find_records(base)
    assert len(killed) == 1
    proc = subprocess.run(CLI + ["run", "--duration-s", "0.3", "--record", str(base), "--json"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert staging_dirs(base) == [], proc.stderr[-2000:]
    assert f"removed {left.name}, the empty staging folder of a dead daemon" in proc.stderr
    assert find_records(base)[0] == killed[0] and len(find_records(base)) == 2  # the killed record kept
    summary = json.loads(proc.stdout)
    assert summary["recording"]["staging_removed"] == [str(left)]
    assert summary["recording"]["staging_recovered"] == []

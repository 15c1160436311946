"""`arcnn-hil sweep --out DIR --resume`: the journal of an interrupted sweep (runtime/sim/sweep.py)."""
from __future__ import annotations

import json
import math

import pytest
import yaml

from runtime.app import EXIT_CONFIG, EXIT_FAULT, EXIT_OK
from runtime.cli import main
from conftest import reaped
from runtime.sim import sweep as sw

SHORT = {"sim.duration_s": 0.3, "sim.steady_start_s": 0.1}
# 2 controllers x 2 cases x 3 samples = 12 runs of 0.3 s.
SPEC = {"controllers": ["arcnn", "pid"], "cases": [1, 4], "transport": "direct", "fixed": dict(SHORT),
        "bound": 1.0e-4,
        "monte_carlo": {"samples": 3, "seed": 5, "parameters": {
            "plant.mass_kg": {"distribution": "uniform", "low": 30.0, "high": 50.0},
            "plant.spool_order": {"distribution": "choice", "values": ["none", "first"]}}}}
RUNS = 12


def write_spec(tmp_path, data=SPEC, name="spec.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def strict_json(text: str):
    return json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))


def outputs(out_dir):
    """What must be identical to an uninterrupted sweep's: the records (JSON and CSV) and the summary."""
    summary = strict_json((out_dir / "summary.json").read_text())
    summary["spec"].pop("source")  # the spec file's path: the reference's is in a folder of its own
    return {"runs.json": (out_dir / "runs.json").read_text(), "runs.csv": (out_dir / "runs.csv").read_text(),
            "summary": {k: summary[k] for k in ("spec", "summary", "base_config")}}


def interrupt_after(monkeypatch, n: int):
    """Ctrl-C (KeyboardInterrupt) when run ``n + 1`` starts (with --jobs 1 the runs are in this process)."""
    plain, seen = sw.run_job, []

    def run_job(job):
        if len(seen) == n:
            raise KeyboardInterrupt
        seen.append(job.index)
        return plain(job)

    monkeypatch.setattr(sw, "run_job", run_job)
    return seen


@pytest.fixture
def reference(tmp_path_factory, capsys):
    """The uninterrupted sweep's --out."""
    base = tmp_path_factory.mktemp("reference")
    path = write_spec(base)
    assert main(["sweep", str(path), "--jobs", "1", "--quiet", "--out", str(base / "out")]) == EXIT_OK
    capsys.readouterr()
    return base / "out"


def interrupted(tmp_path, monkeypatch, capsys, n: int = 5, extra=()):
    """An --out DIR whose sweep was stopped by Ctrl-C after ``n`` runs; (spec path, DIR, stderr)."""
    path = write_spec(tmp_path)
    out = tmp_path / "out"
    interrupt_after(monkeypatch, n)
    assert main(["sweep", str(path), "--jobs", "1", "--out", str(out), *extra]) == 130
    cap = capsys.readouterr()
    monkeypatch.undo()
    assert cap.out == ""
    return path, out, cap.err


def journal_lines(out):
    return (out / sw.JOURNAL_NAME).read_text().splitlines()


# --- interrupted, then resumed ----------------------------------------------------------


def test_ctrl_c_keeps_the_runs_done_and_resume_gives_the_uninterrupted_records(tmp_path, monkeypatch, capsys,
                                                                                reference):
    path, out, err = interrupted(tmp_path, monkeypatch, capsys, n=5)
    # The journal: a header, then the 5 runs done, strictly JSON; the four files not written.
    lines = journal_lines(out)
    header = strict_json(lines[0])
    assert header["journal"] == "arcnn-hil sweep" and header["runs"] == RUNS and header["sets"] == []
    assert [strict_json(line)["run"] for line in lines[1:]] == [0, 1, 2, 3, 4]
    assert sorted(p.name for p in out.iterdir()) == [sw.JOURNAL_NAME]
    # stderr says how many runs it holds and the command to go on.
    assert err.splitlines()[-1] == "arcnn-hil: interrupted"
    assert f"5 of {RUNS} run(s) are kept in {out / sw.JOURNAL_NAME}" in err
    assert f"resume with: arcnn-hil sweep {path} --out {out} --jobs 1 --resume" in err

    ran = []
    plain = sw.run_job
    monkeypatch.setattr(sw, "run_job", lambda job: ran.append(job.index) or plain(job))
    assert main(["sweep", str(path), "--jobs", "1", "--out", str(out), "--resume", "--json"]) == EXIT_OK
    cap = capsys.readouterr()
    assert ran == list(range(5, RUNS))  # the runs done are not run again
    assert outputs(out) == outputs(reference)
    doc = strict_json(cap.out)
    assert doc["timing"]["resumed_runs"] == 5 and doc["runs"] == strict_json((reference / "runs.json").read_text())
    assert "7 run(s) on process pool" in cap.err and "5 more from the journal" in cap.err
    summary = strict_json((out / "summary.json").read_text())
    assert summary["timing"]["resumed_runs"] == 5
    # Done: the journal goes (the four files hold every run), and the same command runs again as a new sweep.
    assert sorted(p.name for p in out.iterdir()) == sorted(sw.OUT_FILES)


def test_an_uninterrupted_sweep_says_it_resumed_nothing(reference):
    assert strict_json((reference / "summary.json").read_text())["timing"]["resumed_runs"] == 0
    assert not (reference / sw.JOURNAL_NAME).exists()


def test_sigint_to_a_pool_sweep_then_resume_gives_the_uninterrupted_records(tmp_path, reference):
    """A real Ctrl-C (SIGINT to the command, a 2-process pool) once some runs are in the journal."""
    import os
    import signal
    import subprocess
    import sys
    import time

    data = json.loads(json.dumps(SPEC))
    data["monte_carlo"]["samples"] = 25  # 100 runs: the sweep is still running when the signal comes
    path = write_spec(tmp_path, data)
    out = tmp_path / "out"
    journal = out / sw.JOURNAL_NAME
    err_path = tmp_path / "stderr"
    p = subprocess.Popen([sys.executable, "-m", "runtime.cli", "sweep", str(path), "--jobs", "2", "--quiet",
                          "--out", str(out)], stdout=subprocess.DEVNULL, stderr=err_path.open("w"),
                         start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    with reaped(p, group=True):
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and p.poll() is None:
            if journal.exists() and journal.read_bytes().count(b"\n") >= 1 + 2:  # the header and 2 runs
                break
            time.sleep(0.005)
        os.kill(p.pid, signal.SIGINT)
        rc = p.wait(timeout=30.0)
    err = err_path.read_text()
    assert rc == 130, err
    kept = len(journal.read_text().splitlines()) - 1
    assert 2 <= kept < 100 and f"{kept} of 100 run(s) are kept" in err and "--resume" in err
    assert not (out / "runs.json").exists()
    assert main(["sweep", str(path), "--jobs", "2", "--quiet", "--out", str(out), "--resume"]) == EXIT_OK
    ref = tmp_path / "ref"
    assert main(["sweep", str(path), "--jobs", "2", "--quiet", "--out", str(ref)]) == EXIT_OK
    assert outputs(out) == outputs(ref)
    assert strict_json((out / "summary.json").read_text())["timing"]["resumed_runs"] == kept


def test_resume_with_every_run_in_the_journal_only_writes_the_files(tmp_path, monkeypatch, capsys, reference):
    # The disk full when writing --out after the last run: exit 1, the journal kept; --resume then runs nothing.
    path = write_spec(tmp_path)
    out = tmp_path / "out"

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(sw, "write_figure", full_disk)
    assert main(["sweep", str(path), "--jobs", "1", "--quiet", "--csv", "--out", str(out)]) == EXIT_FAULT
    err = capsys.readouterr().err
    assert f"{RUNS} of {RUNS} run(s) are kept" in err and "--resume" in err
    assert sorted(p.name for p in out.iterdir()) == [sw.JOURNAL_NAME]
    monkeypatch.undo()
    monkeypatch.setattr(sw, "run_job", lambda job: pytest.fail("a run done ran again"))
    assert main(["sweep", str(path), "--jobs", "1", "--out", str(out), "--resume", "--json"]) == EXIT_OK
    cap = capsys.readouterr()
    assert outputs(out) == outputs(reference)
    timing = strict_json(cap.out)["timing"]
    assert timing["resumed_runs"] == RUNS and timing["workers"] == 0 and timing["wall_per_run_s"] is None
    assert "0 run(s) on process pool" in cap.err


def test_nonfinite_metrics_come_back_from_the_journal_as_they_were(tmp_path, monkeypatch, capsys):
    # The journal is strict JSON (null), and says what each null stood for: the CSV writes nan / inf.
    def fake(job):
        bad = {0: math.nan, 1: math.inf, 2: -math.inf}.get(job.index % 4, 1.0e-6 * (job.index + 1))
        return job.index, {"transport": "direct", "steady_max_error_m": bad, "rms_error_m": 1.0e-7,
                           "diverged": not math.isfinite(bad), "runaway": False, "error": None}, 0.001

    path = write_spec(tmp_path)
    monkeypatch.setattr(sw, "run_job", fake)
    assert main(["sweep", str(path), "--jobs", "1", "--quiet", "--out", str(tmp_path / "ref")]) == EXIT_OK
    out = tmp_path / "out"
    calls = []

    def fake_then_ctrl_c(job):
        if len(calls) == 7:
            raise KeyboardInterrupt
        calls.append(job.index)
        return fake(job)

    monkeypatch.setattr(sw, "run_job", fake_then_ctrl_c)
    assert main(["sweep", str(path), "--jobs", "1", "--quiet", "--out", str(out)]) == 130
    lines = [strict_json(line) for line in journal_lines(out)[1:]]
    assert [r["metrics"]["steady_max_error_m"] for r in lines[:3]] == [None, None, None]
    assert [r["nonfinite"] for r in lines[:3]] == [{"steady_max_error_m": t} for t in ("nan", "inf", "-inf")]
    assert "nonfinite" not in lines[3]
    monkeypatch.setattr(sw, "run_job", fake)
    assert main(["sweep", str(path), "--jobs", "1", "--quiet", "--out", str(out), "--resume"]) == EXIT_OK
    capsys.readouterr()
    assert outputs(out) == outputs(tmp_path / "ref")
    assert ",nan," in (out / "runs.csv").read_text() and ",-inf," in (out / "runs.csv").read_text()


def test_resume_on_dask_gives_the_pool_records(tmp_path, monkeypatch, capsys, reference):
    import os

    distributed = pytest.importorskip("distributed", reason="the 'dask' extra is not installed")
    path, out, _ = interrupted(tmp_path, monkeypatch, capsys, n=4)
    saved = dict(os.environ)  # distributed's nanny sets MALLOC_* in this process's environment
    try:
        spec = sw.read_spec(path)
        journal = sw.Journal.load(out, sw.journal_header(spec), resume=True)
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                      dashboard_address=None) as cluster, distributed.Client(cluster) as client:
            result = sw.sweep(spec, dask=client, journal=journal)
        journal.close()
    finally:
        os.environ.clear()
        os.environ.update(saved)
    assert result["timing"]["engine"] == "dask" and result["timing"]["resumed_runs"] == 4
    assert json.loads(sw.jsonsafe.dumps(result["runs"])) == strict_json((reference / "runs.json").read_text())
    # The calling process appended the Dask results to the journal as they came.
    assert sorted(strict_json(line)["run"] for line in journal_lines(out)[1:]) == list(range(RUNS))


# --- journals that are not resumed ------------------------------------------------------


def _changed_spec(tmp_path):
    data = json.loads(json.dumps(SPEC))
    data["monte_carlo"]["seed"] = 6
    write_spec(tmp_path, data)
    return [], "the spec ("


def _changed_set(tmp_path):
    return ["--set", "plant.supply_pressure_pa=6.5e6"], "the --set items ([] there, "


def _changed_config(tmp_path):
    from runtime.config.tree import DEFAULT_CONFIG

    other = tmp_path / "other.yaml"
    other.write_text(DEFAULT_CONFIG.read_text())
    return ["--config", str(other)], "the configuration file ("


def _changed_content(tmp_path):
    rig = tmp_path / "rig.yaml"  # the file the interrupted sweep ran on (see the test), edited since
    rig.write_text(rig.read_text() + "\n# edited\n")
    return ["--config", str(rig)], "the configuration file's content ("


@pytest.mark.parametrize("change", [_changed_spec, _changed_set, _changed_config, _changed_content])
def test_the_journal_of_another_sweep_is_refused(tmp_path, monkeypatch, capsys, change):
    extra = []
    if change is _changed_content:  # the journal made with this file, which is then edited
        from runtime.config.tree import DEFAULT_CONFIG

        (tmp_path / "rig.yaml").write_text(DEFAULT_CONFIG.read_text())
        extra = ["--config", str(tmp_path / "rig.yaml")]
    path, out, _ = interrupted(tmp_path, monkeypatch, capsys, n=3, extra=extra)
    before = (out / sw.JOURNAL_NAME).read_bytes()
    args, words = change(tmp_path)
    monkeypatch.setattr(sw, "run_job", lambda job: pytest.fail("ran"))
    assert main(["sweep", str(path), "--jobs", "1", "--out", str(out), "--resume", *args]) == EXIT_CONFIG
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and "Traceback" not in cap.err, cap.err
    assert "is the journal of another sweep: " in cap.err and words in cap.err
    assert cap.err.count(" there, ") == 1  # what differs, and that alone
    assert (out / sw.JOURNAL_NAME).read_bytes() == before


def test_the_journal_of_another_version_is_refused(tmp_path, monkeypatch, capsys):
    path, out, _ = interrupted(tmp_path, monkeypatch, capsys, n=2)
    monkeypatch.setattr(sw, "_version", lambda: "9.9.9")
    assert main(["sweep", str(path), "--jobs", "1", "--out", str(out), "--resume"]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert "the package version (0" in err and "9.9.9 here)" in err and err.count("\n") == 1


def test_a_cut_off_last_line_is_ignored_with_a_note(tmp_path, monkeypatch, capsys, reference):
    path, out, _ = interrupted(tmp_path, monkeypatch, capsys, n=5)
    journal = out / sw.JOURNAL_NAME
    data = journal.read_bytes()
    journal.write_bytes(data[:-40])  # killed while writing run 4's line
    ran = []
    plain = sw.run_job
    monkeypatch.setattr(sw, "run_job", lambda job: ran.append(job.index) or plain(job))
    assert main(["sweep", str(path), "--jobs", "1", "--quiet", "--out", str(out), "--resume"]) == EXIT_OK
    err = capsys.readouterr().err
    assert err == (f"arcnn-hil sweep: --resume: {journal}: ignored its last line (6), cut off when the sweep was "
                   "stopped; that run is run again\n")
    assert ran == list(range(4, RUNS))
    assert outputs(out) == outputs(reference)


def test_a_cut_off_line_is_dropped_before_the_next_runs_are_appended(tmp_path, monkeypatch, capsys):
    path, out, _ = interrupted(tmp_path, monkeypatch, capsys, n=5)
    journal = out / sw.JOURNAL_NAME
    journal.write_bytes(journal.read_bytes()[:-40])
    interrupt_after(monkeypatch, 3)  # resumed, and interrupted again
    assert main(["sweep", str(path), "--jobs", "1", "--quiet", "--out", str(out), "--resume"]) == 130
    capsys.readouterr()
    runs = [strict_json(line)["run"] for line in journal_lines(out)[1:]]  # every line whole
    assert runs == [0, 1, 2, 3, 4, 5, 6]


def test_a_damaged_line_before_the_last_is_refused(tmp_path, monkeypatch, capsys):
    path, out, _ = interrupted(tmp_path, monkeypatch, capsys, n=5)
    journal = out / sw.JOURNAL_NAME
    lines = journal.read_text().splitlines(keepends=True)
    lines[2] = lines[2][:30] + "\n"
    journal.write_text("".join(lines))
    before = journal.read_bytes()
    monkeypatch.setattr(sw, "run_job", lambda job: pytest.fail("ran"))
    assert main(["sweep", str(path), "--jobs", "1", "--out", str(out), "--resume"]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert err.startswith(f"arcnn-hil sweep: --resume: {journal}: line 3 is damaged (") and err.count("\n") == 1
    assert journal.read_bytes() == before


@pytest.mark.parametrize("line, words", [
    ('{"run": 0, "wall_s": 0.1, "metrics": {}}\n', "run 0 is there twice"),
    ('{"run": 12, "wall_s": 0.1, "metrics": {}}\n', "run 12 is not a run of this sweep"),
    ('{"run": 7, "wall_s": 0.1}\n', "line 7 is damaged"),
    ("[1, 2]\n", "not a run's record"),
    ("\n", "line 7 is damaged"),
])
def test_a_line_that_is_no_run_of_this_sweep_is_refused(tmp_path, monkeypatch, capsys, line, words):
    path, out, _ = interrupted(tmp_path, monkeypatch, capsys, n=5)
    with (out / sw.JOURNAL_NAME).open("a") as fh:
        fh.write(line)
    assert main(["sweep", str(path), "--jobs", "1", "--out", str(out), "--resume"]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert "line 7 is damaged" in err and words in err and err.count("\n") == 1


def test_a_journal_without_resume_is_refused(tmp_path, monkeypatch, capsys):
    path, out, _ = interrupted(tmp_path, monkeypatch, capsys, n=3)
    before = (out / sw.JOURNAL_NAME).read_bytes()
    monkeypatch.setattr(sw, "plan", lambda *a, **k: pytest.fail("planned"))  # refused before the planning
    assert main(["sweep", str(path), "--jobs", "1", "--out", str(out)]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert err == (f"arcnn-hil sweep: --out {out}: {sw.JOURNAL_NAME} holds the runs of an unfinished sweep; add "
                   "--resume to go on with them, or remove it to start again\n")
    assert (out / sw.JOURNAL_NAME).read_bytes() == before


def test_resume_without_a_journal_starts_from_the_first_run(tmp_path, capsys, reference):
    path = write_spec(tmp_path)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--jobs", "1", "--quiet", "--out", str(out), "--resume"]) == EXIT_OK
    err = capsys.readouterr().err
    assert err == (f"arcnn-hil sweep: --resume: no journal ({sw.JOURNAL_NAME}) in {out}: the sweep starts from "
                   "its first run\n")
    assert outputs(out) == outputs(reference)


def test_resume_needs_out(tmp_path, capsys):
    assert main(["sweep", str(write_spec(tmp_path)), "--jobs", "1", "--resume"]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert "--resume: needs --out DIR" in err and err.count("\n") == 1


def test_a_sweep_that_fails_before_any_run_leaves_no_journal(tmp_path, monkeypatch, capsys):
    # A journal of no run would only refuse the next try without --resume.
    pytest.importorskip("distributed", reason="the 'dask' extra is not installed")
    path = write_spec(tmp_path)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--dask", "not-an-address"]) == EXIT_CONFIG
    assert "not a scheduler address" in capsys.readouterr().err
    assert not (out / sw.JOURNAL_NAME).exists()
    interrupt_after(monkeypatch, 0)  # Ctrl-C in the first run
    assert main(["sweep", str(path), "--jobs", "1", "--out", str(out)]) == 130
    assert "kept" not in capsys.readouterr().err and not (out / sw.JOURNAL_NAME).exists()


def test_a_journal_that_cannot_be_written_does_not_stop_the_sweep(tmp_path, monkeypatch, capsys, reference):
    class FullDisk:
        def __init__(self, fh):
            self.fh, self.lines = fh, 0

        def write(self, text):
            if self.lines == 3:
                raise OSError(28, "No space left on device")
            self.lines += 1
            return self.fh.write(text)

        def flush(self):
            self.fh.flush()

        def close(self):
            self.fh.close()

    plain = sw.Journal.begin

    def begin(self, n_jobs):
        done = plain(self, n_jobs)
        self._fh = FullDisk(self._fh)
        return done

    monkeypatch.setattr(sw.Journal, "begin", begin)
    path = write_spec(tmp_path)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--jobs", "1", "--quiet", "--out", str(out)]) == EXIT_OK
    err = capsys.readouterr().err
    assert err == (f"arcnn-hil sweep: cannot write the journal {out / sw.JOURNAL_NAME}: No space left on device; "
                   "the sweep goes on without it (it keeps the 3 run(s) written before)\n")
    assert outputs(out) == outputs(reference)

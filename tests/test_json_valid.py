"""Every JSON the program writes is valid JSON: a non-finite float is ``null``, never ``NaN`` / ``Infinity``.

Each writer is driven with a non-finite value (a diverged run, or a unit-level call) and its output
parsed with ``parse_constant=reject``: ``json.loads`` calls it for ``NaN``, ``Infinity`` and
``-Infinity`` only, so the tokens ``jq`` and browsers refuse fail the test. Readers take old records
(with the tokens) and new ones (with null) alike.
"""
from __future__ import annotations

import io
import json
import math
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from runtime.cli import main
from runtime.record import jsonsafe
from runtime.record.jsonsafe import json_safe
from runtime.sim.report import JSON_KEYS

from conftest import CONFIGS, ROOT

# A 1 g load with one RK4 substep: the plant goes non-finite within a few samples, every run diverges
# (tests/test_controllers.py::test_a_plant_integrated_past_any_use_ends_the_run_as_diverged).
DIVERGE = ["--set", "plant.mass_kg=0.001", "--set", "plant.substeps=1",
           "--set", "sim.duration_s=0.5", "--set", "sim.steady_start_s=0.25"]
RUNAWAY_INF_KEYS = ("steady_max_error_m", "rms_error_m", "max_abs_command_v", "ratio_to_paper")


def reject(token):
    raise AssertionError(f"not JSON: the token {token!r}")


def strict(text: str):
    """``text`` parsed as standard JSON (no NaN / Infinity tokens)."""
    return json.loads(text, parse_constant=reject)


def test_reject_sees_the_tokens():
    """The checker itself: the tokens Python writes by default are refused, null is not."""
    for bad in (json.dumps(math.nan), json.dumps([math.inf]), json.dumps({"x": -math.inf})):
        with pytest.raises(AssertionError, match="not JSON"):
            strict(bad)
    assert strict("[null, 1.5]") == [None, 1.5]


# ------------------------------------------------------------------ the one json_safe


def test_json_safe_nulls_non_finite_floats_and_keeps_every_key():
    obj = {"a": math.nan, "b": [math.inf, -math.inf, 1.5, (2, math.nan)], "c": {"d": np.float64(math.inf),
           "e": np.float32("nan"), "f": np.float32(0.5)}, "g": True, "h": 3, "i": None, "j": "NaN", 7: 0.0}
    out = json_safe(obj)
    assert out == {"a": None, "b": [None, None, 1.5, [2, None]], "c": {"d": None, "e": None, "f": np.float32(0.5)},
                   "g": True, "h": 3, "i": None, "j": "NaN", 7: 0.0}
    assert list(out) == list(obj) and list(out["c"]) == list(obj["c"])
    assert obj["a"] != obj["a"]  # the input is not changed
    text = jsonsafe.dumps(obj, default=lambda o: o.item())
    assert strict(text)["c"] == {"d": None, "e": None, "f": 0.5}


def test_the_writers_refuse_what_json_safe_would_miss(monkeypatch):
    """``allow_nan=False``: a value that slips past json_safe raises, it is never written as a token."""
    monkeypatch.setattr(jsonsafe, "json_safe", lambda x: x)
    with pytest.raises(ValueError, match="not JSON compliant"):
        jsonsafe.dumps({"x": math.nan})
    with pytest.raises(ValueError, match="not JSON compliant"):
        jsonsafe.dump([math.inf], io.StringIO())


def test_what_default_makes_of_an_object_is_made_safe_too():
    class Odd:
        def item(self):
            return math.inf

    assert strict(jsonsafe.dumps({"x": Odd()}, default=lambda o: o.item())) == {"x": None}


def test_nonfinite_text_says_what_a_null_stood_for():
    assert [jsonsafe.nonfinite_text(x) for x in (math.nan, math.inf, -math.inf, 1.0, 3, None, "inf")] == \
        ["nan", "inf", "-inf", None, None, None, None]


def test_the_sweep_uses_the_shared_json_safe():
    from runtime.sim import sweep

    assert sweep.json_safe is json_safe


def test_summary_json_is_valid_and_reads_back(tmp_path):
    """write_json_atomic / Summary.write (every record's summary.json): a NaN figure is null."""
    from runtime.record.signals import Summary, write_json_atomic

    p = write_json_atomic(tmp_path / "a.json", {"x": math.nan, "y": [np.float64(-math.inf)], "z": {1, 2}})
    assert strict(p.read_text()) == {"x": None, "y": [None], "z": [1, 2]}
    s = Summary(tmp_path / "summary.json", {"loop": {"cpu_pct": math.inf}})
    s.write(tracking_error_rms_m=math.nan)
    assert strict(s.path.read_text()) == {"loop": {"cpu_pct": None}, "tracking_error_rms_m": None}
    assert Summary.read(s.path) == {"loop": {"cpu_pct": None}, "tracking_error_rms_m": None}


# ------------------------------------------------------------------ sim, its records, report


@pytest.fixture(scope="module")
def diverged_dir(tmp_path_factory):
    """`sim --out` of a run that diverges; its `--json` output beside it."""
    out = tmp_path_factory.mktemp("diverged") / "out"
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "sim", "--controller", "arc,pid", "--case", "1",
                           "--json", "--quiet", "--no-report", "--out", str(out), *DIVERGE],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out, proc.stdout


def test_sim_json_of_a_diverged_run_is_valid(diverged_dir):
    out, stdout = diverged_dir
    runs = strict(stdout)
    assert [r["controller"] for r in runs] == ["arc", "pid"]
    for r in runs:
        assert list(r) == list(JSON_KEYS)  # no key renamed or dropped
        assert r["diverged"] is True and r["runaway"] is True  # what the nulls below stand for: +inf
        for k in RUNAWAY_INF_KEYS:
            assert r[k] is None, k
        assert r["paper_steady_max_error_m"] > 0 and r["valve_limit_v"] > 0
    # `sim --out`'s listing is the same list (with which record and invocation each run is of,
    # keys it adds after these); each record's summary.json is valid too.
    listing = strict((out / "summary.json").read_text())
    assert [{k: e[k] for k in JSON_KEYS} for e in listing] == runs
    assert [e["record"] for e in listing] == ["arc_case1", "pid_case1"]
    for r in runs:
        s = strict((out / f"{r['controller']}_case1" / "summary.json").read_text())
        assert s["diverged"] is True and s["steady_max_error_m"] is None and "record" in s


def _old_style(path):
    """A record's summary.json as this program wrote it before: +inf as the token Infinity."""
    s = strict(path.read_text())
    for k in RUNAWAY_INF_KEYS:
        if s.get(k, 0) is None:
            s[k] = math.inf
    text = json.dumps(s, indent=2)
    assert "Infinity" in text
    path.write_text(text + "\n")


@pytest.fixture(scope="module")
def old_dir(diverged_dir, tmp_path_factory):
    out, _ = diverged_dir
    old = tmp_path_factory.mktemp("old") / "out"
    shutil.copytree(out, old)
    for rec in ("arc_case1", "pid_case1"):
        _old_style(old / rec / "summary.json")
    listing = strict((old / "summary.json").read_text())
    for r in listing:
        for k in RUNAWAY_INF_KEYS:
            r[k] = math.inf
    (old / "summary.json").write_text(json.dumps(listing, indent=2) + "\n")
    assert "Infinity" in (old / "summary.json").read_text()
    return old


@pytest.mark.parametrize("which", ["new", "old"])
def test_report_json_is_valid_for_new_and_old_records(which, diverged_dir, old_dir, capsys):
    out = diverged_dir[0] if which == "new" else old_dir
    assert main(["report", str(out), "--json", "--no-figures"]) == 0
    listing = strict(capsys.readouterr().out)
    assert [r["controller"] for r in listing] == ["arc", "pid"]
    for r in listing:
        assert list(r) == list(JSON_KEYS) and r["diverged"] is True
        assert all(r[k] is None for k in RUNAWAY_INF_KEYS)
    # One record: its `sim --json` object, from its summary.json.
    assert main(["report", str(out / "pid_case1"), "--json", "--no-figures"]) == 0
    (m,) = strict(capsys.readouterr().out)
    assert list(m) == list(JSON_KEYS) and m["controller"] == "pid" and m["diverged"] is True
    assert all(m[k] is None for k in RUNAWAY_INF_KEYS)


@pytest.mark.parametrize("which", ["new", "old"])
def test_report_reads_a_null_figure_as_a_runaway(which, diverged_dir, old_dir, capsys):
    """The table and the page show a diverged run the same from either kind of record: inf, not a
    'value of the wrong type' warning (a null made the table raise before)."""
    from runtime.sim.record import Record
    from runtime.sim.record_report import record_metrics

    out = diverged_dir[0] if which == "new" else old_dir
    assert main(["report", str(out), "--no-figures"]) == 0
    cap = capsys.readouterr()
    assert "wrong type" not in cap.err, cap.err
    pid_line = next(line for line in cap.out.splitlines() if line.startswith("pid "))
    assert pid_line.split()[2:] == ["inf", "1.30e-02", "inf", "inf", "inf", "True"]
    m = record_metrics(Record(out / "pid_case1"))
    assert all(m[k] == math.inf for k in RUNAWAY_INF_KEYS) and m["diverged"] is True
    if which == "new":
        assert main(["report", str(out), "--out", str(out / "page")]) == 0
        capsys.readouterr()
        page = (out / "page" / "report.html").read_text()
        assert "<td>inf</td>" in page


@pytest.mark.parametrize("which", ["new", "old"])
def test_replay_reads_a_diverged_record_of_either_kind(which, diverged_dir, old_dir, capsys):
    out = diverged_dir[0] if which == "new" else old_dir
    assert main(["replay", str(out / "pid_case1"), "--json"]) == 0
    res = strict(capsys.readouterr().out)
    assert res["match"] and res["controller"] == "pid" and res["nonfinite"] == {}


def test_metrics_from_json():
    from runtime.sim.report import metrics_from_json

    m = metrics_from_json({"steady_max_error_m": None, "rms_error_m": 1e-6, "ratio_to_paper": None,
                           "paper_steady_max_error_m": None, "oscillation_frequency_hz": None})
    assert m == {"steady_max_error_m": math.inf, "rms_error_m": 1e-6, "ratio_to_paper": None,
                 "paper_steady_max_error_m": None, "oscillation_frequency_hz": None}
    assert metrics_from_json({"ratio_to_paper": None, "paper_steady_max_error_m": 2.6e-4})["ratio_to_paper"] == math.inf
    assert "max_abs_command_v" not in metrics_from_json({})  # a key the file lacks stays missing


# ------------------------------------------------------------------ replay


def test_replay_json_of_a_nan_command_is_valid_and_says_what_it_was(tmp_path, capsys):
    """A record whose command went NaN at one row: the divergence's figures are null, `nonfinite` keeps
    which (it was the token NaN before)."""
    from runtime.config.tree import load_config
    from runtime.record.reader import read_records
    from runtime.record.signals import SignalWriter
    from runtime.sim.runs import run_many

    from conftest import replace_path

    cfg = load_config(CONFIGS / "emulated-rig.yaml")
    cfg = replace_path(replace_path(cfg, "sim.steady_start_s", 0.1), "sim.duration_s", 0.2)
    run_many(replace_path(cfg, "record.dir", str(tmp_path)), [("pid", 1)], "bus", 1)
    rec = tmp_path / "pid_case1"
    rows = read_records(rec / "signals.npy.xz").records.copy()
    k = 57
    rows["command_v"][k] = np.nan
    names = rows.dtype.names
    with SignalWriter(rec / "signals.npy.xz", names, [rows.dtype[n].str.lstrip("<|") for n in names]) as w:
        for r in rows.tolist():
            assert w.put(r)
    assert main(["replay", str(rec), "--json"]) == 4
    res = strict(capsys.readouterr().out)
    d = res["first_divergence"]
    assert d["row"] == k and d["recorded_v"] is None and d["delta_v"] is None
    assert isinstance(d["replayed_v"], float)
    assert d["nonfinite"] == {"recorded_v": "nan", "delta_v": "nan"}
    assert res["max_abs_delta_v"] is None and res["nonfinite"] == {"max_abs_delta_v": "nan"}
    assert res["divergences"][0] == d


# ------------------------------------------------------------------ robustness


def test_robustness_json_of_a_diverged_row_is_valid(tmp_path, capsys):
    (tmp_path / "tiny.yaml").write_text(textwrap.dedent(f"""\
        extends: {CONFIGS / "emulated-rig.yaml"}
        name: tiny
        plant:
          mass_kg: 0.001
          substeps: 1
        """))
    code = main(["robustness", "--suite", str(tmp_path), "--controller", "arcnn,arc", "--case", "1",
                 "--duration-s", "0.5", "--json", "--jobs", "1"])
    rows = strict(capsys.readouterr().out)
    assert code == 4 and len(rows) == 2
    for r in rows:
        assert r["runaway"] is True and not r["pass"] and "runaway" in r["reasons"]
        assert r["steady_max_error_m"] is None and r["max_abs_command_v"] is None
    arcnn = next(r for r in rows if r["controller"] == "arcnn")
    assert "arcnn_over_arc" in arcnn and arcnn["arcnn_over_arc"] is None  # inf / inf: NaN before


# ------------------------------------------------------------------ the daemons and status


def test_control_and_run_summary_json_is_valid(capsys):
    """`control --json` / `run --json` (daemon.print_summary): a non-finite figure is null, keys kept."""
    from runtime.rt.daemon import print_summary

    summary = {"schema": "arcnn-hil.control-summary/1", "state": "FAULT", "armed_cycles": 3,
               "tracking_error_max_m": math.inf, "tracking_error_rms_m": math.nan,
               "loop": {"cpu_pct": math.nan, "period_jitter_us": {"p99": None}}}
    print_summary(summary, True)
    out = strict(capsys.readouterr().out)
    assert out == {"schema": "arcnn-hil.control-summary/1", "state": "FAULT", "armed_cycles": 3,
                   "tracking_error_max_m": None, "tracking_error_rms_m": None,
                   "loop": {"cpu_pct": None, "period_jitter_us": {"p99": None}}}


def test_plant_summary_json_is_valid():
    """`plant --json`, in its own process (the daemon applies its real-time set-up to the process)."""
    code = textwrap.dedent("""\
        import math, sys
        import runtime.rt.plant_daemon as pd
        inner = pd.plant_summary
        pd.plant_summary = lambda node, cfg: dict(inner(node, cfg), test_value=math.nan, test_list=[math.inf])
        from runtime.cli import main
        sys.exit(main(["plant", "--json", "--duration-s", "0.1", "--no-record"]))
        """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = strict(proc.stdout)
    assert s["schema"] == "arcnn-hil.plant-summary/1" and s["test_value"] is None and s["test_list"] == [None]
    assert "nonfinite_samples" in s


def test_latency_test_json_is_valid(monkeypatch, capsys):
    import argparse

    from runtime.rt import latency_test

    def fake(rate_hz, duration_s, cfg, work=None, progress=None):
        return {"schema": latency_test.REPORT_SCHEMA, "loop": {"cpu_pct": math.nan, "max_gap_us": math.inf},
                "verdict": {"band": "good"}}

    monkeypatch.setattr(latency_test, "run_latency_test", fake)
    ap = argparse.ArgumentParser()
    latency_test.register(ap.add_subparsers())
    a = ap.parse_args(["latency-test", "--json", "--duration-s", "0.05", "--priority", "0"])
    assert a.func(a) == 0
    r = strict(capsys.readouterr().out)
    assert r["loop"] == {"cpu_pct": None, "max_gap_us": None} and r["schema"] == latency_test.REPORT_SCHEMA


def test_status_json_lines_are_valid():
    from runtime.rt.status import watch

    class View:
        def offer(self, *frame):
            pass

        def snapshot(self, now_ns, t0=0):
            return {"t_s": (now_ns - t0) * 1e-9, "controller_seen": True, "cycle_rate_hz": math.inf,
                    "tracking_error_m": math.nan, "emulator": None}

    class Link:
        def __init__(self, clock):
            self.clock = clock

        def recv(self, timeout_s):
            self.clock[0] += int(timeout_s * 1e9) + 1
            return None

        def drain(self, handler, n):
            return 0

    clock = [0]
    out = io.StringIO()
    watch(Link(clock), View(), duration_s=2.5, as_json=True, out=out, clock_ns=lambda: clock[0])
    lines = [strict(line) for line in out.getvalue().splitlines()]
    assert len(lines) == 2
    assert all(x["cycle_rate_hz"] is None and x["tracking_error_m"] is None and "emulator" in x for x in lines)

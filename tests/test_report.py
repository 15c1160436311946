"""`arcnn-hil report`: every figure and one self-contained page, for sim and real-time records."""
from __future__ import annotations

import base64
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from runtime.cli import main
from runtime.sim.record import Record, find_records
from runtime.sim.record_report import envelope, record_metrics, true_values
from runtime.sim.runs import run_many

from conftest import ROOT, replace_path

PNG = b"\x89PNG\r\n\x1a\n"
PER_CASE = ("reference", "tracking_error", "command", "pressures", "estimates", "disturbance")


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory, rig_cfg):
    out = tmp_path_factory.mktemp("simreport")
    cfg = replace_path(replace_path(rig_cfg, "sim.steady_start_s", 0.4), "sim.duration_s", 0.8)
    cfg = replace_path(cfg, "record.dir", str(out))
    run_many(cfg, [("arcnn", 4), ("arc", 4), ("pid", 4)], "bus", 1)
    return out


def page_images(page: str) -> list[bytes]:
    return [base64.b64decode(m) for m in re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)]


def test_report_writes_every_figure_and_one_self_contained_page(sim_dir, capsys):
    assert main(["report", str(sim_dir)]) == 0
    names = {p.name for p in sim_dir.iterdir()}
    figures = [f"{n}_case4.png" for n in PER_CASE]
    assert set(figures) <= names and "report.html" in names
    for f in figures:
        assert (sim_dir / f).read_bytes()[:8] == PNG
    page = (sim_dir / "report.html").read_text()
    images = page_images(page)
    # Every figure is in the page, byte for byte; the page needs no other file.
    assert sorted(images) == sorted((sim_dir / f).read_bytes() for f in figures)
    assert not re.search(r'(src|href)="(?!data:)', page)
    # The summary table: one row per record, the sim metrics.
    for name in ("arcnn_case4", "arc_case4", "pid_case4"):
        assert f"<td>{name}</td>" in page
    assert "steady max |e| (m)" in page
    assert "wrote" in capsys.readouterr().err


def test_report_json_is_the_sim_listing(sim_dir, capsys):
    assert main(["report", str(sim_dir), "--json", "--no-figures"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["controller"], r["case"]) for r in rows] == [("arcnn", 4), ("arc", 4), ("pid", 4)]
    for r in rows:
        rec = Record(sim_dir / f"{r['controller']}_case4")
        assert r["steady_max_error_m"] == rec.summary["steady_max_error_m"]


def test_the_truth_and_the_steady_window_the_figures_use(sim_dir, rig_cfg):
    rec = Record(sim_dir / "arcnn_case4")
    truth = true_values(rec)
    p = rig_cfg.plant
    assert truth["theta1"] == p.viscous_damping_n_s_m and truth["theta4"] == p.leakage_m5_n_s
    assert truth["valve_gain_hat"] == pytest.approx(0.5)  # case 4 halves the valve input
    m = record_metrics(rec)
    assert m["steady_max_error_m"] == rec.summary["steady_max_error_m"]
    # The envelope is the largest |e| of each bin: its maximum is the run's largest |e|.
    t, e = rec.column("t"), rec.column("true_error_m")
    tc, env = envelope(t, e, bins=50)
    assert len(env) == 50 and np.nanmax(env) == np.max(np.abs(e))
    assert np.all(np.diff(tc) > 0)


def test_report_on_a_real_time_record_draws_the_loop_timing(rt_run, tmp_path):
    rec = rt_run[0]
    out = tmp_path / "report"
    assert main(["report", str(rec), "--out", str(out)]) == 0
    names = {p.name for p in out.iterdir()}
    assert {f"{n}_case2.png" for n in PER_CASE} | {"loop_timing.png", "report.html"} <= names
    page = (out / "report.html").read_text()
    assert (out / "loop_timing.png").read_bytes() in page_images(page)
    assert "jitter p99 (µs)" in page
    assert find_records(rec) == [rec]  # the record itself is left as it was


def test_matplotlib_is_loaded_only_to_draw(sim_dir):
    code = ("import sys; from runtime.cli import main; rc = main(['report', sys.argv[1], '--json', '--no-figures']);"
            "print('matplotlib' in sys.modules, file=sys.stderr); sys.exit(rc)")
    proc = subprocess.run([sys.executable, "-c", code, str(sim_dir)], capture_output=True, text=True, timeout=60,
                          cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == "False"


def test_report_on_nothing_says_so(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "no run record" in capsys.readouterr().err


def test_a_damaged_record_is_drawn_as_far_as_it_reads_and_said(sim_dir, tmp_path, capsys):
    """A cut signal log, a broken summary and an unreadable record in one folder: report still
    writes the others, names each damaged file on stderr and on the page (it said nothing: figures
    of a cut log beside the whole run's metrics, a sim record taken for a real-time one)."""
    import shutil

    d = tmp_path / "sim"
    shutil.copytree(sim_dir, d)
    sig = d / "arcnn_case4" / "signals.npy.xz"
    sig.write_bytes(sig.read_bytes()[:-1])
    (d / "arc_case4" / "summary.json").write_text('{"controller": "arc", ')
    (d / "pid_case4" / "signals.npy.xz").write_bytes(b"")
    assert main(["report", str(d), "--out", str(tmp_path / "fig")]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err
    warnings = [line for line in err.splitlines() if "warning:" in line]
    assert any("arcnn_case4/signals.npy.xz" in w and "torn or corrupt" in w for w in warnings), err
    assert any("arc_case4/summary.json: not valid JSON" in w for w in warnings), err
    assert any("pid_case4/signals.npy.xz" in w and "record left out" in w for w in warnings), err
    page = (tmp_path / "fig" / "report.html").read_text()
    assert "Damaged record(s)" in page and "arc_case4/summary.json: not valid JSON" in page
    assert Record(d / "arc_case4").role == "sim"  # from its rows (no loop timing), not "real-time"


def test_a_hand_edited_summary_gives_warnings_not_tracebacks(sim_dir, tmp_path, capsys):
    import shutil

    rec = tmp_path / "arcnn_case4"
    shutil.copytree(sim_dir / "arcnn_case4", rec)
    s = json.loads((rec / "summary.json").read_text())
    s.update(case=99, max_abs_command_v="big", schema="arcnn-hil.summary/9", record=dict(s["record"], role=5))
    del s["record"]["closed_unix"]
    (rec / "summary.json").write_text(json.dumps(s))
    assert main(["report", str(rec), "--out", str(tmp_path / "fig")]) == 0  # case 99 was a KeyError
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for said in ("record.role is int 5", "schema 'arcnn-hil.summary/9'", "was not closed", "wrong type"):
        assert said in err, (said, err)


def test_sim_out_into_a_record_is_refused(sim_dir, capsys):
    """`sim --out` writes DIR/summary.json: into a record it replaced the record's own summary."""
    rec = sim_dir / "arcnn_case4"
    before = (rec / "summary.json").read_bytes()
    for out in (rec, rec / "sub"):
        assert main(["sim", "--controller", "pid", "--case", "1", "--duration-s", "0.1", "--out", str(out),
                     "--quiet"]) == 2
        assert "is a run record" in capsys.readouterr().err
    assert (rec / "summary.json").read_bytes() == before and not (rec / "sub").exists()


def test_a_column_renamed_in_the_header_is_refused(sim_dir, tmp_path, capsys):
    """One flipped bit renames a column in the unchecked header ('command_v' -> 'commanf_v'): the
    report drew without it and said nothing; the summary names the columns the writer wrote."""
    import shutil

    rec = tmp_path / "arcnn_case4"
    shutil.copytree(sim_dir / "arcnn_case4", rec)
    sig = rec / "signals.npy.xz"
    raw = sig.read_bytes()
    assert raw.count(b"'command_v'") == 1
    sig.write_bytes(raw.replace(b"'command_v'", b"'commanf_v'"))
    assert main(["report", str(rec), "--no-figures"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "signals.npy.xz" in err and "record.columns" in err, err


def test_a_missing_can_log_or_a_broken_config_is_said(sim_dir, tmp_path, capsys):
    import shutil

    rec = tmp_path / "arcnn_case4"
    shutil.copytree(sim_dir / "arcnn_case4", rec)
    (rec / "can.blf").unlink()
    (rec / "config.yaml").write_text("loop: [\n")
    assert main(["report", str(rec), "--no-figures"]) == 0
    err = capsys.readouterr().err
    assert "can.blf: missing" in err and "config.yaml" in err and "without the true values" in err, err

"""`arcnn-hil robustness`: suites of overlay files, one table, a pass mark per row, exit 4 on a failure."""
import json
import textwrap

import pytest

from runtime.cli import main
from runtime.config.tree import load_config
from runtime.sim.robustness import error_bound_m, judge, paper_figure_m, suite_files

from conftest import CONFIGS

SUITE = CONFIGS / "robustness"
KINDS = ("mass", "friction", "bulk-modulus", "leakage", "supply-pressure", "spool", "sensor-noise",
         "sensor-latency", "delay-", "trajectory", "realistic")


def test_shipped_suite_covers_the_kinds_and_every_file_loads():
    files = suite_files(SUITE)
    names = [p.stem for p in files]
    for kind in KINDS:
        assert any(n.startswith(kind) for n in names), kind
    for p in files:
        cfg = load_config(p)
        assert cfg.name.startswith("robustness-"), p
    # The mismatch rows say what they expect; the rest are held to the paper's figure.
    bounded = {p.stem for p in files if load_config(p).robustness.expect == "bounded"}
    assert bounded == {"latency-1-told-0", "latency-0-told-1", "latency-2-told-1"}


def _write(tmp_path, name, body):
    (tmp_path / name).write_text(textwrap.dedent(body).replace("RIG", str(CONFIGS / "emulated-rig.yaml")))


def test_suite_runs_and_marks_rows(tmp_path, capsys):
    """A two-file suite: a heavier plant passes; a row held to an impossible bound fails (exit 4)."""
    _write(tmp_path, "heavy.yaml", """\
        extends: RIG
        name: heavy
        plant:
          mass_kg: 56.0
        """)
    _write(tmp_path, "strict.yaml", """\
        extends: RIG
        name: strict
        robustness:
          expect: bounded
          bounded_error_m: 1.0e-9
        """)
    code = main(["robustness", "--suite", str(tmp_path), "--controller", "arcnn,arc", "--case", "1",
                 "--duration-s", "6", "--json", "--jobs", "2"])
    rows = json.loads(capsys.readouterr().out)
    assert code == 4
    by = {(r["config"], r["controller"]): r for r in rows}
    assert len(rows) == 4
    assert by[("heavy", "arcnn")]["pass"] and by[("heavy", "arc")]["pass"]
    assert by[("heavy", "arcnn")]["arcnn_over_arc"] is not None
    assert not by[("strict", "arcnn")]["pass"]
    assert any("error" in reason for reason in by[("strict", "arcnn")]["reasons"])


def test_table_output_and_all_pass_exit_code(tmp_path, capsys):
    _write(tmp_path, "nominal.yaml", "extends: RIG\nname: n\n")
    assert main(["robustness", "--suite", str(tmp_path), "--controller", "arcnn", "--case", "3",
                 "--duration-s", "8"]) == 0
    out = capsys.readouterr().out
    assert "nominal" in out and "PASS" in out and "1 of 1 rows pass" in out


def test_a_bad_suite_is_a_configuration_error(tmp_path, capsys):
    assert main(["robustness", "--suite", str(tmp_path / "missing")]) == 2
    _write(tmp_path, "bad.yaml", "extends: RIG\nplant:\n  mass_kgg: 3.0\n")
    assert main(["robustness", "--suite", str(tmp_path)]) == 2
    assert "plant.mass_kgg" in capsys.readouterr().err


def _row(controller, err, **kw):
    row = {"config": "c", "case": 3, "controller": controller, "steady_max_error_m": err, "runaway": False,
           "limit_cycle": False, "steady_saturated_fraction": 0.0, "bound_m": 5e-4}
    row.update(kw)
    return row


@pytest.mark.parametrize("row, reason", [
    (_row("arcnn", 1e-4, limit_cycle=True), "limit cycle"),
    (_row("arcnn", 1e-4, steady_saturated_fraction=0.05), "valve limit"),
    (_row("arcnn", 6e-4), "error"),
    (_row("arcnn", 2.5e-5), "x ARC"),  # ARC at 2e-5 below: 1.25 × ARC
])
def test_judge_names_each_failure(row, reason):
    rows = judge([row, _row("arc", 2e-5, bound_m=None)])
    assert not rows[0]["pass"]
    assert any(reason in r for r in rows[0]["reasons"])
    assert rows[1]["pass"]


def test_arcnn_within_a_sensor_lsb_of_arc_passes():
    """Below one position LSB (1 µm) the difference is quantisation, not the network's doing."""
    rows = judge([_row("arcnn", 2.6e-6), _row("arc", 1.9e-6)])
    assert rows[0]["pass"]


def test_error_bounds(rig_cfg):
    """The issue's pass mark: ARCNN within the paper's figure; ARC and PID judged on stability and valve."""
    assert error_bound_m(rig_cfg, "arcnn", 1) == 2.6e-4 and error_bound_m(rig_cfg, "arcnn", 4) == 1e-3
    assert error_bound_m(rig_cfg, "arc", 3) is None and error_bound_m(rig_cfg, "pid", 1) is None
    assert paper_figure_m("arc", 3) == 1.5e-3
    assert paper_figure_m("arc", 2) == 2.6e-2  # the paper: ARC beats PID (2.6e-2) in case 2

"""Result tables of `arcnn-hil sim` and `arcnn-hil report`, and the signal table as CSV.

Runs are kept as run records (runtime/sim/record.py) and drawn by
runtime/sim/record_report.py; the CSV writer stays for tools and for
comparing sizes (benchmarks/bench_record_loop.py --sizes).
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from runtime.sim.direct import RunResult

# Keys of each run's JSON object; other tools read them, so only ever add.
JSON_KEYS = ("controller", "case", "case_name", "transport", "steady_max_error_m", "rms_error_m",
             "max_abs_command_v", "diverged", "paper_steady_max_error_m", "ratio_to_paper",
             "valve_saturated_fraction", "wall_time_s",
             # Steady-window honesty (runtime/sim/steadiness.py); `diverged` includes a limit cycle.
             "runaway", "limit_cycle", "steady_saturated_fraction", "saturation_entries_per_s",
             "oscillation_command_v", "oscillation_error_m", "oscillation_frequency_hz", "valve_limit_v")


# Keys a run's metrics always hold a number in (runtime/sim/metrics.py). Their only non-finite
# value is +inf (a runaway: `diverged` and `runaway` true), which JSON writes as null
# (runtime/record/jsonsafe.py) and records before that as the token Infinity.
ALWAYS_NUMBER_KEYS = ("steady_max_error_m", "rms_error_m", "max_abs_command_v")


def metrics_from_json(m: dict) -> dict:
    """One run's metrics as read back from JSON: a null where a number always is reads as +inf.

    Old records (``Infinity``, read as inf by ``json.loads``) and new ones (``null``) give the
    same dict; a key the file does not have stays missing. ``ratio_to_paper`` is null also
    when the paper gives no figure: it reads as +inf only where ``paper_steady_max_error_m``
    is a number.
    """
    out = dict(m)
    for k in ALWAYS_NUMBER_KEYS:
        if k in out and out[k] is None:
            out[k] = math.inf
    paper = out.get("paper_steady_max_error_m")
    if "ratio_to_paper" in out and out["ratio_to_paper"] is None and isinstance(paper, (int, float)) \
            and not isinstance(paper, bool) and paper > 0:
        out["ratio_to_paper"] = math.inf
    return out


def _fmt(x, spec=".2e"):
    return "—" if x is None else format(x, spec)


def format_table(metrics: list[dict]) -> str:
    head = (f"{'controller':10s} {'case':>4s}  {'steady max |e| (m)':>18s}  {'paper (m)':>9s}  "
            f"{'ratio':>6s}  {'RMS e (m)':>9s}  {'max |u| (V)':>11s}  {'diverged':>8s}")
    lines = [head, "-" * len(head)]
    for m in metrics:
        lines.append(
            f"{m['controller']:10s} {m['case']:>4d}  {_fmt(m['steady_max_error_m']):>18s}  "
            f"{_fmt(m['paper_steady_max_error_m']):>9s}  {_fmt(m['ratio_to_paper'], '.3f'):>6s}  "
            f"{_fmt(m['rms_error_m']):>9s}  {_fmt(m['max_abs_command_v'], '.2f'):>11s}  {str(m['diverged']):>8s}")
    lines.extend(comparison_lines(metrics))
    return "\n".join(lines)


def comparison_lines(metrics: list[dict]) -> list[str]:
    """ARCNN against ARC and PID per case, where both ran."""
    by = {(m["controller"], m["case"]): m for m in metrics}
    out = []
    for case in sorted({m["case"] for m in metrics}):
        a, b, p = by.get(("arcnn", case)), by.get(("arc", case)), by.get(("pid", case))
        parts = []
        # No None here: sim's metrics always hold a number, and report reads them back with
        # metrics_from_json (a runaway's null is +inf again).
        if a and b:
            parts.append(f"ARC/ARCNN = {b['steady_max_error_m'] / a['steady_max_error_m']:.2f}")
        if a and p:
            parts.append(f"PID/ARCNN = {p['steady_max_error_m'] / a['steady_max_error_m']:.0f}")
        if parts:
            out.append(f"case {case}: " + ", ".join(parts))
    return ([""] + out) if out else []


def json_records(metrics: list[dict]) -> list[dict]:
    return [{k: m.get(k) for k in JSON_KEYS} for m in metrics]


def write_signals(result: RunResult, out_dir: Path) -> Path:
    """``<controller>_case<N>.csv``: every sample, ``%.9g`` (what `sim --out` wrote before run records)."""
    path = out_dir / f"{result.controller}_case{result.case}.csv"
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(result.columns)
        # Every sample is kept; 20 s at 1 kHz is 20k rows.
        for row in result.signals:
            w.writerow([f"{x:.9g}" for x in row])
    return path


def read_signals(path: Path) -> tuple[tuple[str, ...], np.ndarray]:
    """The column names and the signal table of a file :func:`write_signals` wrote."""
    with path.open() as fh:
        columns = tuple(next(csv.reader(fh)))
    return columns, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)

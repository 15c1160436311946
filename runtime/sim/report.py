"""Result tables, signal files and figures for `arcnn-hil sim` and `arcnn-hil report`.

Figures follow the paper's Figures 3–9: tracking errors of the three
controllers per case, parameter estimates, and the disturbance with its
estimate.  Matplotlib runs headless (Agg); nothing here is on a loop path.
"""
from __future__ import annotations

import csv
import json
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
            f"{_fmt(m['rms_error_m']):>9s}  {m['max_abs_command_v']:>11.2f}  {str(m['diverged']):>8s}")
    lines.extend(comparison_lines(metrics))
    return "\n".join(lines)


def comparison_lines(metrics: list[dict]) -> list[str]:
    """ARCNN against ARC and PID per case, where both ran."""
    by = {(m["controller"], m["case"]): m for m in metrics}
    out = []
    for case in sorted({m["case"] for m in metrics}):
        a, b, p = by.get(("arcnn", case)), by.get(("arc", case)), by.get(("pid", case))
        parts = []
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


def write_figures(results: list[RunResult], out_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    cases = sorted({r.case for r in results})
    colours = {"arcnn": "tab:red", "arc": "tab:blue", "pid": "tab:green"}
    for case in cases:
        runs = [r for r in results if r.case == case]
        fig, axes = plt.subplots(len(runs), 1, figsize=(8, 2.2 * len(runs)), sharex=True, squeeze=False)
        for ax, r in zip(axes[:, 0], runs):
            ax.plot(r.column("t"), r.column("error_m"), color=colours.get(r.controller, "k"), lw=0.8)
            ax.set_ylabel(f"{r.controller.upper()}\nerror (m)")
            ax.grid(alpha=0.3)
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        axes[-1, 0].set_xlabel("t (s)")
        fig.suptitle(f"Tracking error, case {case}")
        fig.tight_layout()
        written.append(_save(fig, out_dir / f"tracking_error_case{case}.png"))
        plt.close(fig)

        adaptive = [r for r in runs if r.has("theta1")]
        if adaptive:
            fig, axes = plt.subplots(5, 1, figsize=(8, 9), sharex=True)
            names = ("theta1", "theta2", "theta3", "theta4", "valve_gain_hat")
            labels = ("θ̂1 = B (N·s/m)", "θ̂2 = Af (N)", "θ̂3 = dn (N)", "θ̂4 = Ct (m⁵/(N·s))", "θ̂5 valve gain")
            for ax, n, lab in zip(axes, names, labels):
                for r in adaptive:
                    ax.plot(r.column("t"), r.column(n), color=colours.get(r.controller, "k"), lw=0.9, label=r.controller.upper())
                ax.set_ylabel(lab, fontsize=8)
                ax.grid(alpha=0.3)
            axes[0].legend(loc="lower right", fontsize=8)
            axes[-1].set_xlabel("t (s)")
            fig.suptitle(f"Parameter estimates, case {case}")
            fig.tight_layout()
            written.append(_save(fig, out_dir / f"estimates_case{case}.png"))
            plt.close(fig)

        nn = [r for r in runs if r.controller == "arcnn"]
        if nn:
            r = nn[0]
            fig, ax = plt.subplots(figsize=(8, 3))
            ax.plot(r.column("t"), r.column("disturbance_true"), color="k", lw=1.0, label="true (valve input, V)")
            ax.plot(r.column("t"), r.column("disturbance_estimate"), color="tab:red", lw=0.9, ls="--",
                    label="ARCNN estimate Ŵᵀh")
            written.append(_finish_single(plt, fig, ax, "disturbance", f"Disturbance and its estimate, case {case}",
                                          out_dir / f"disturbance_case{case}.png"))

        fig, ax = plt.subplots(figsize=(8, 3))
        for r in runs:
            ax.plot(r.column("t"), r.column("command_v"), color=colours.get(r.controller, "k"), lw=0.7,
                    label=r.controller.upper())
        written.append(_finish_single(plt, fig, ax, "valve command (V)", f"Valve command, case {case}",
                                      out_dir / f"command_case{case}.png"))
    return written


def _finish_single(plt, fig, ax, ylabel: str, title: str, path: Path) -> Path:
    """Label, save and close a one-axes figure over time."""
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def write_outputs(results: list[RunResult], metrics: list[dict], out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    files = [write_signals(r, out_dir) for r in results]
    (out_dir / "summary.json").write_text(json.dumps(json_records(metrics), indent=2) + "\n")
    files.append(out_dir / "summary.json")
    files.extend(write_figures(results, out_dir))
    return files

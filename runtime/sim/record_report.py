"""`arcnn-hil report DIR`: PNG figures and one self-contained HTML page from run records.

``DIR`` is one record (sim or real time) or a directory of records (``sim
--out``).  Records are grouped by disturbance case; each group gets:

``reference_caseN.png``   reference and position (the truth where the record has it)
``tracking_error_caseN.png``  |e| envelope on a log scale, every controller on one
                          axis (the largest |e| in each of ~400 bins), steady window shaded
``command_caseN.png``     valve command, one panel per controller (none hides another)
``pressures_caseN.png``   chamber pressures P1, P2
``estimates_caseN.png``   adaptive estimates, with the true values (emulated runs:
                          the record's ``plant:`` section) as dashed lines
``disturbance_caseN.png`` disturbance estimate against the truth, in its unit (V at
                          the valve input, N as a force)
``loop_timing.png``       real-time records: histograms of wake lateness, compute
                          time and sensor-in → row latency

and ``report.html`` shows them all (images inlined as base64, no other file
needed) under the summary table.  matplotlib is imported only here, when
figures are written.
"""
from __future__ import annotations

import base64
import html
import math
from pathlib import Path

import numpy as np

from runtime.sim.record import Record, RecordError, find_records, why_not_record
from runtime.sim.report import metrics_from_json

COLOURS = {"arcnn": "tab:red", "arc": "tab:blue", "pid": "tab:green"}
# Drawing order: the saturating PID first and thinnest, ARCNN last, on top.
ORDER = {"pid": 0, "arc": 1, "arcnn": 2}
WIDTHS = {"pid": 0.6, "arc": 0.9, "arcnn": 1.1}

ESTIMATES = (
    ("theta1", "θ̂1 = B (N·s/m)"), ("theta2", "θ̂2 = Af (N)"), ("theta3", "θ̂3 = dn (N)"),
    ("theta4", "θ̂4 = Ct (m⁵/(N·s))"), ("valve_gain_hat", "θ̂5 valve gain (–)"), ("mass_hat", "m̂ (kg)"),
)


def true_values(rec: Record) -> dict[str, float]:
    """The true value of each estimate, where the record knows it (emulated runs)."""
    cfg = rec.config
    if cfg is None or not rec.emulated:
        return {}
    p, m = cfg.plant, cfg.model
    out = {"theta1": p.viscous_damping_n_s_m, "theta2": p.coulomb_friction_n, "theta3": p.nominal_disturbance_n,
           "theta4": p.leakage_m5_n_s, "mass_hat": p.mass_kg}
    if rec.case is not None:
        from plant_emulator.model import DISTURBANCE_CASES

        fn = DISTURBANCE_CASES.get(rec.case)
        if fn is None:  # a hand-edited case: no true valve gain to draw
            return out
        out["valve_gain_hat"] = p.flow_gain / m.flow_gain * (fn(1.0, 0.0, 0.0) - fn(0.0, 0.0, 0.0))
    return out


def disturbance_unit(rec: Record) -> str:
    cfg = rec.config
    name = rec.controller or "arcnn"
    try:
        channel = getattr(cfg.controllers, name).network.channel
    except AttributeError:
        return "V"
    return "N" if channel == "force" else "V"


def _key(rec: Record):
    return (rec.case if rec.case is not None else 0, ORDER.get(rec.controller or "", 9), str(rec.path))


def _time(rec: Record) -> np.ndarray:
    return rec.column("t")


def _error(rec: Record) -> np.ndarray:
    """The error the summary judges: the truth where the record has it, else the measurement."""
    return rec.column("true_error_m" if rec.has("true_error_m") else "error_m")


def arming_time(rec: Record) -> float | None:
    if "stepped" not in rec.columns:
        return 0.0
    idx = np.flatnonzero(rec.column("stepped") > 0)
    return float(_time(rec)[idx[0]]) if idx.size else None


def steady_window(rec: Record) -> tuple[float, float] | None:
    """Sim: [sim.steady_start_s, end]; real time: the same span after the arming."""
    cfg = rec.config
    if cfg is None or not len(rec):
        return None
    t = _time(rec)
    t_arm = 0.0 if not rec.real_time else arming_time(rec)
    if t_arm is None:
        return None
    start = t_arm + cfg.sim.steady_start_s
    return (start, float(t[-1])) if start < t[-1] else None


def record_metrics(rec: Record) -> dict:
    """What the table shows for one record (sim: its ``sim --json`` metrics; real time: from the log)."""
    s = rec.summary
    out = {"record": rec.path.name, "controller": rec.controller or "—", "case": rec.case, "kind": rec.role,
           "rows": len(rec)}
    if rec.problems:
        out["problems"] = list(rec.problems)
    if not rec.real_time:
        m = metrics_from_json(s)  # a runaway's figures: null in new records, Infinity in old ones, inf here
        for k in ("steady_max_error_m", "rms_error_m", "max_abs_command_v", "diverged", "ratio_to_paper"):
            out[k] = m.get(k)
        return out
    if not (rec.has("error_m") or rec.has("true_error_m")):  # a plant record: no reference
        out["samples"] = len(rec)
        out["fault"] = s.get("state")
        return out
    e = _error(rec)
    stepped = np.isfinite(e)
    if stepped.any():
        a = np.abs(e[stepped])
        out["max_error_m"] = float(a.max())
        out["rms_error_m"] = float(np.sqrt(np.mean(a * a)))
    win = steady_window(rec)
    if win is not None:
        t = _time(rec)
        m = (t >= win[0]) & stepped
        if m.any():
            out["steady_max_error_m"] = float(np.abs(e[m]).max())
    u = np.abs(rec.column("command_v"))
    out["max_abs_command_v"] = float(np.nanmax(u)) if np.isfinite(u).any() else None
    loop = s.get("loop", {})
    jitter = loop.get("period_jitter_us")
    out["jitter_p99_us"] = jitter.get("p99") if isinstance(jitter, dict) else None
    out["missed"] = loop.get("missed_total")
    out["frames_lost"] = s.get("frames_lost")
    rd = s.get("recording", {})
    out["record_dropped"] = (rd.get("rows_dropped", 0) or 0) + (rd.get("frames_dropped", 0) or 0) if rd else None
    out["fault"] = s.get("fault")
    return out


# --------------------------------------------------------------------------------------
# Figures


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _style(rec: Record) -> dict:
    name = rec.controller or ""
    return {"color": COLOURS.get(name, "k"), "lw": WIDTHS.get(name, 0.9), "label": (name or rec.role).upper()}


def _legend(ax, **kw) -> None:
    """A legend when something is labelled (a record of a run stopped at once may draw nothing)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _shade_steady(ax, recs) -> None:
    win = steady_window(recs[0])
    if win is not None:
        ax.axvspan(win[0], win[1], color="0.85", alpha=0.5, lw=0, label="steady window")


def envelope(t: np.ndarray, e: np.ndarray, bins: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """The largest |e| in each of ``bins`` equal time bins (bins without data: NaN)."""
    ok = np.isfinite(e) & np.isfinite(t)
    if not ok.any():
        return np.array([]), np.array([])
    t, a = t[ok], np.abs(e[ok])
    edges = np.linspace(t[0], t[-1] + 1e-12, bins + 1)
    idx = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, bins - 1)
    env = np.full(bins, np.nan)
    np.fmax.at(env, idx, a)
    return 0.5 * (edges[:-1] + edges[1:]), env


def figures_for_case(recs: list[Record], out: Path, case) -> list[Path]:
    plt = _plt()
    written = []
    tag = f"_case{case}" if case is not None else ""
    title_case = f", case {case}" if case is not None else ""
    recs = sorted(recs, key=_key)
    positioned = [r for r in recs if r.has("true_position_m") or r.has("position_m")]
    errors = [r for r in recs if r.has("error_m") or r.has("true_error_m")]
    commanded = [r for r in recs if r.has("command_v")]
    pressured = [r for r in recs if r.has("true_p1_pa") or r.has("p1_pa")]
    if positioned:
        written.append(_reference_figure(plt, positioned, out, tag, title_case))
    if errors:
        written.append(_error_figure(plt, errors, out, tag, title_case))
    if commanded:
        written.append(_command_figure(plt, commanded, out, tag, title_case))
    if pressured:
        written.append(_pressure_figure(plt, pressured, out, tag, title_case))
    written += _estimate_figures(plt, recs, out, tag, title_case)
    return written


def _reference_figure(plt, recs, out, tag, title_case):
    fig, ax = plt.subplots(figsize=(8, 3.2))
    ref_drawn = False
    for r in recs:
        t = _time(r)
        if not ref_drawn and r.has("reference_m"):
            ax.plot(t, r.column("reference_m"), color="k", lw=2.2, alpha=0.35, label="reference")
            ref_drawn = True
        y = r.column("true_position_m" if r.has("true_position_m") else "position_m")
        ax.plot(t, y, ls="--", **_style(r))
    ax.set_xlabel("t (s)")
    ax.set_ylabel("position (m)")
    ax.set_title(f"Reference and position{title_case}")
    ax.grid(alpha=0.3)
    _legend(ax, fontsize=8, loc="upper right")
    return _save(plt, fig, out / f"reference{tag}.png")


def _error_figure(plt, recs, out, tag, title_case):
    """|e| envelope, log scale, every controller on one axis."""
    fig, ax = plt.subplots(figsize=(8, 3.6))
    _shade_steady(ax, recs)
    for r in recs:
        tc, env = envelope(_time(r), _error(r))
        if env.size:
            ax.semilogy(tc, np.where(env > 0, env, np.nan), drawstyle="steps-mid", **_style(r))
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|e| (m), max per bin")
    ax.set_title(f"Tracking error envelope{title_case}" + (" (true position)" if recs[0].has("true_error_m") else ""))
    ax.grid(alpha=0.3, which="both")
    _legend(ax, fontsize=8, loc="upper right")
    return _save(plt, fig, out / f"tracking_error{tag}.png")


def _command_figure(plt, recs, out, tag, title_case):
    """One panel per controller: none hides another (PID saturates at the valve limit)."""
    fig, axes = plt.subplots(len(recs), 1, figsize=(8, 1.9 * len(recs) + 0.6), sharex=True, squeeze=False)
    for ax, r in zip(axes[:, 0], recs):
        st = _style(r)
        ax.plot(_time(r), r.column("command_v"), color=st["color"], lw=0.7)
        ax.set_ylabel(f"{st['label']}\nu (V)", fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t (s)")
    axes[0, 0].set_title(f"Valve command{title_case}")
    return _save(plt, fig, out / f"command{tag}.png")


def _pressure_figure(plt, recs, out, tag, title_case):
    fig, axes = plt.subplots(len(recs), 1, figsize=(8, 1.9 * len(recs) + 0.6), sharex=True, squeeze=False)
    for ax, r in zip(axes[:, 0], recs):
        pre = "true_" if r.has("true_p1_pa") else ""
        t = _time(r)
        ax.plot(t, r.column(pre + "p1_pa") * 1e-6, color="tab:purple", lw=0.8, label="P1")
        ax.plot(t, r.column(pre + "p2_pa") * 1e-6, color="tab:orange", lw=0.8, label="P2")
        ax.set_ylabel(f"{_style(r)['label']}\nMPa", fontsize=8)
        ax.grid(alpha=0.3)
    _legend(axes[0, 0], fontsize=8, loc="upper right", ncol=2)
    axes[-1, 0].set_xlabel("t (s)")
    axes[0, 0].set_title(f"Chamber pressures{title_case}")
    return _save(plt, fig, out / f"pressures{tag}.png")


def _estimate_figures(plt, recs, out, tag, title_case):
    """Adaptive estimates with the true values; the disturbance estimate with its unit."""
    written = []
    adaptive = [r for r in recs if r.has("theta1")]
    if adaptive:
        names = [(n, lab) for n, lab in ESTIMATES if any(r.has(n) for r in adaptive)]
        truth = true_values(adaptive[0])
        fig, axes = plt.subplots(len(names), 1, figsize=(8, 1.75 * len(names) + 0.6), sharex=True, squeeze=False)
        for ax, (n, lab) in zip(axes[:, 0], names):
            for r in adaptive:
                if r.has(n):
                    ax.plot(_time(r), r.column(n), **_style(r))
            if n in truth:
                ax.axhline(truth[n], color="k", ls="--", lw=0.9, label="true")
            ax.set_ylabel(lab, fontsize=8)
            ax.grid(alpha=0.3)
        _legend(axes[0, 0], fontsize=8, loc="lower right", ncol=3)
        axes[-1, 0].set_xlabel("t (s)")
        axes[0, 0].set_title(f"Parameter estimates{title_case}" + ("" if truth else " (no true values: not emulated)"))
        written.append(_save(plt, fig, out / f"estimates{tag}.png"))

    # Disturbance estimate, with its unit.
    dist = [r for r in recs if r.has("disturbance_estimate")]
    if dist:
        fig, ax = plt.subplots(figsize=(8, 3.2))
        unit = disturbance_unit(dist[0])
        r0 = dist[0]
        if r0.has("disturbance_true") and unit == "V":
            ax.plot(_time(r0), r0.column("disturbance_true"), color="k", lw=1.4, alpha=0.6,
                    label="true (valve-input equivalent)")
        for r in dist:
            st = _style(r)
            ax.plot(_time(r), r.column("disturbance_estimate"), ls="--", color=st["color"], lw=st["lw"],
                    label=f"{st['label']} estimate Ŵᵀh")
        ax.set_xlabel("t (s)")
        ax.set_ylabel(f"disturbance ({unit})")
        ax.set_title(f"Disturbance and its estimate{title_case}")
        ax.grid(alpha=0.3)
        _legend(ax, fontsize=8, loc="upper right")
        written.append(_save(plt, fig, out / f"disturbance{tag}.png"))
    return written


def loop_timing_figure(recs: list[Record], out: Path) -> Path | None:
    rt = [r for r in recs if r.has("late_us")]
    if not rt:
        return None
    plt = _plt()
    cols = (("late_us", "wake lateness (µs)"), ("compute_us", "wake → row (µs)"), ("in_out_us", "sensor in → row (µs)"))
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.2))
    for ax, (c, lab) in zip(axes, cols):
        for r in rt:
            x = r.column(c)
            x = x[np.isfinite(x)]
            if not x.size:
                continue
            hi = max(float(np.percentile(x, 99.9)) * 1.2, 1.0)
            st = _style(r)
            ax.hist(np.clip(x, 0, hi), bins=80, range=(0, hi), histtype="step", color=st["color"], lw=1.0,
                    label=f"{st['label']}: p50 {np.percentile(x, 50):.0f}, p99 {np.percentile(x, 99):.0f}")
        ax.set_yscale("log")
        ax.set_xlabel(lab)
        ax.grid(alpha=0.3)
        _legend(ax, fontsize=7)
    axes[0].set_ylabel("cycles")
    fig.suptitle("Loop timing per cycle (last bin: at or above the 99.9th percentile × 1.2)", fontsize=9)
    return _save(plt, fig, out / "loop_timing.png")


# --------------------------------------------------------------------------------------
# The page


def _cell(v) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.3e}" if (abs(v) < 1e-2 or abs(v) >= 1e4) and v != 0 else f"{v:.3g}"
    return html.escape(str(v))


TABLE_KEYS = (("record", "record"), ("kind", "kind"), ("controller", "controller"), ("case", "case"),
              ("rows", "rows"), ("steady_max_error_m", "steady max |e| (m)"), ("max_error_m", "max |e| (m)"),
              ("rms_error_m", "RMS e (m)"), ("ratio_to_paper", "ratio to paper"),
              ("max_abs_command_v", "max |u| (V)"), ("diverged", "diverged"), ("jitter_p99_us", "jitter p99 (µs)"),
              ("missed", "missed deadlines"), ("frames_lost", "frames lost"), ("record_dropped", "not recorded"),
              ("fault", "fault"))


def write_page(metrics: list[dict], figures: list[Path], out: Path, title: str,
               problems: list[str] = ()) -> Path:
    keys = [(k, lab) for k, lab in TABLE_KEYS if any(m.get(k) is not None for m in metrics)]
    rows = "\n".join("<tr>" + "".join(f"<td>{_cell(m.get(k))}</td>" for k, _ in keys) + "</tr>" for m in metrics)
    head = "".join(f"<th>{html.escape(lab)}</th>" for _, lab in keys)
    imgs = []
    for f in figures:
        data = base64.b64encode(f.read_bytes()).decode("ascii")
        imgs.append(f'<figure><img alt="{html.escape(f.stem)}" src="data:image/png;base64,{data}">'
                    f"<figcaption>{html.escape(f.name)}</figcaption></figure>")
    # A damaged record is drawn as far as it reads: the page says so above the table.
    warn = ("" if not problems else '<div class="problems"><b>Damaged record(s):</b><ul>'
            + "".join(f"<li>{html.escape(q)}</li>" for q in problems) + "</ul></div>\n")
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em; color: #222; max-width: 1100px; }}
table {{ border-collapse: collapse; font-size: 0.85em; margin-bottom: 1.5em; }}
th, td {{ border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: right; }}
th {{ background: #eee; }} td:first-child, th:first-child {{ text-align: left; }}
figure {{ margin: 0 0 1.2em 0; }} img {{ max-width: 100%; }}
figcaption {{ font-size: 0.75em; color: #666; }}
.problems {{ border: 2px solid #c00; background: #fee; padding: 0.4em 0.8em; margin-bottom: 1.2em; }}
</style></head><body>
<h1>{html.escape(title)}</h1>
{warn}<table><thead><tr>{head}</tr></thead><tbody>
{rows}
</tbody></table>
{"".join(imgs)}
</body></html>
"""
    path = out / "report.html"
    path.write_text(page, encoding="utf-8")
    return path


def write_report(path: str | Path, out: str | Path | None = None, figures: bool = True) -> dict:
    """Figures and the page for the record(s) at ``path``; returns ``{"metrics", "files"}``."""
    paths = find_records(path)
    if not paths:
        raise FileNotFoundError(why_not_record(path))
    recs, problems = [], []
    for p in paths:
        try:
            recs.append(Record(p))
        except RecordError as exc:
            if len(paths) == 1:
                raise
            problems.append(f"{exc}: record left out")  # one unreadable record of a `sim --out` folder
    if not recs:
        raise RecordError("; ".join(problems))
    recs.sort(key=_key)
    out = Path(out) if out is not None else Path(path)
    out.mkdir(parents=True, exist_ok=True)
    # The table in the registry's order (arcnn, arc, pid) per case; figures draw PID first.
    from runtime.control.registry import CONTROLLERS

    rank = {n: i for i, n in enumerate(CONTROLLERS)}
    table = sorted(recs, key=lambda r: (r.case if r.case is not None else 0, rank.get(r.controller or "", 99),
                                        r.path.name))
    metrics = [record_metrics(r) for r in table]
    for r in table:  # the CAN log is read only to check it: figures do not use it
        try:
            r.frames()
        except RecordError as exc:
            r.problems.append(str(exc))
        if r.config is None:
            r.problems.append(f"{r.path / 'config.yaml'}: {r.config_error}: drawn without the true values and "
                              "the steady window")
    problems += [q for r in table for q in r.problems]
    files: list[Path] = []
    if figures:
        for case in sorted({r.case for r in recs}, key=lambda c: (c is None, c)):
            group = [r for r in recs if r.case == case and len(r)]
            if group:
                files += figures_for_case(group, out, case)
        lt = loop_timing_figure(recs, out)
        if lt is not None:
            files.append(lt)
        title = f"arcnn-hil report: {Path(path).resolve().name}"
        files.append(write_page(metrics, [f for f in files if f.suffix == ".png"], out, title, problems))
    return {"metrics": metrics, "files": files, "records": recs, "problems": problems}

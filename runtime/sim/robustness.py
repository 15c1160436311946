"""`arcnn-hil robustness`: every suite configuration × controller × disturbance case, one table.

A suite is a directory of configuration files, each usually an overlay
(``extends: ../emulated-rig.yaml``) that changes what the true plant, its
sensors or the loop are (``plant:``, ``sensors:``, ``loop:``) and, where a
rig engineer would know it, what the controller is told (``model:``).  The
shipped suite is ``configs/robustness/``; any directory of such files works.

Pass mark per row (docs/controller.md §10):

- not diverged: no runaway and no limit cycle (runtime/sim/steadiness.py);
- the command within the valve limit: at most 1 % of the steady window on
  the limit (the limit-cycle test's own threshold);
- the error (ARCNN rows): at most the paper's ARCNN figure for its case
  (2.6e-4, 3e-4, 5e-4, 1e-3 m), or ``robustness.bounded_error_m`` for a
  configuration with ``robustness.expect: bounded``.  ARC and PID rows are
  judged on stability and the valve only; the paper's figure for them is
  shown beside their error (``paper_m``);
- ARCNN against ARC on the same configuration and case (when both ran): at
  most 1.1 × ARC + 1 µm (one position-sensor LSB: differences below it are
  not measured, they are quantisation).

Exit code 0 when every row passes, 4 (``EXIT_CHECK``) otherwise.
"""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from runtime.app import EXIT_CHECK, EXIT_OK
from runtime.errors import ConfigError
from runtime.record import jsonsafe

PAPER_ARC_CASE2_BOUND_M = 2.6e-2  # "better than PID": the paper's PID figure in case 2
ARCNN_OVER_ARC_LIMIT = 1.1
ARCNN_OVER_ARC_SLACK_M = 1e-6
SATURATED_FRACTION_LIMIT = 0.01


def suite_files(suite: Path) -> list[Path]:
    """The configuration files of a suite, sorted by name."""
    if not suite.is_dir():
        raise ConfigError("", f"robustness suite {suite} is not a directory")
    files = sorted(p for p in suite.iterdir() if p.suffix in (".yaml", ".yml") and p.is_file())
    if not files:
        raise ConfigError("", f"robustness suite {suite} has no .yaml files")
    return files


def error_bound_m(cfg, controller: str, case: int) -> float | None:
    """The steady maximum error a row must stay within (None: no bound; only ARCNN rows have one)."""
    from runtime.sim.metrics import PAPER_STEADY_MAX_ERROR_M

    if controller != "arcnn":
        return None
    if cfg.robustness.expect == "bounded":
        return cfg.robustness.bounded_error_m
    return PAPER_STEADY_MAX_ERROR_M[("arcnn", case)]


def paper_figure_m(controller: str, case: int) -> float | None:
    """The paper's steady maximum error for this controller and case (ARC case 2: its PID figure,
    which the paper says ARC beats), for reference beside the row's own."""
    from runtime.sim.metrics import PAPER_STEADY_MAX_ERROR_M

    if controller == "arc" and case == 2:
        return PAPER_ARC_CASE2_BOUND_M
    return PAPER_STEADY_MAX_ERROR_M.get((controller, case))


def judge(rows: list[dict]) -> list[dict]:
    """Add ``pass`` and ``reasons`` to each row (rows of one suite run, ARC and ARCNN side by side)."""
    arc = {(r["config"], r["case"]): r for r in rows if r["controller"] == "arc"}
    for r in rows:
        reasons = []
        if r["runaway"]:
            reasons.append("runaway")
        if r["limit_cycle"]:
            reasons.append("limit cycle")
        sat = r["steady_saturated_fraction"]
        if sat is not None and sat > SATURATED_FRACTION_LIMIT:
            reasons.append(f"valve limit {100 * sat:.1f} % of the steady window")
        bound = r["bound_m"]
        if bound is not None and not r["steady_max_error_m"] <= bound:
            reasons.append(f"error {r['steady_max_error_m']:.2e} > {bound:.2e} m")
        a = arc.get((r["config"], r["case"]))
        r["arcnn_over_arc"] = None
        if r["controller"] == "arcnn" and a is not None and a["steady_max_error_m"] > 0:
            r["arcnn_over_arc"] = r["steady_max_error_m"] / a["steady_max_error_m"]
            if not r["steady_max_error_m"] <= ARCNN_OVER_ARC_LIMIT * a["steady_max_error_m"] + ARCNN_OVER_ARC_SLACK_M:
                reasons.append(f"ARCNN {r['arcnn_over_arc']:.2f} x ARC")
        r["reasons"] = reasons
        r["pass"] = not reasons
    return rows


def run_suite(suite: Path, controllers, cases, jobs: int | None, transport: str = "direct",
              duration_s: float | None = None, sets=()) -> list[dict]:
    """Load every file of ``suite``, run every controller × case, return judged rows."""
    from runtime.config.tree import load_config

    configs = []
    for path in suite_files(suite):
        cfg = load_config(path, sets=sets)
        if duration_s is not None:
            sim = dataclasses.replace(cfg.sim, duration_s=duration_s,
                                      steady_start_s=min(cfg.sim.steady_start_s, duration_s / 2))
            cfg = dataclasses.replace(cfg, sim=sim)
        configs.append((path, cfg))
    work = [(cfg, name, case, transport) for _, cfg in configs for case in cases for name in controllers]
    results = run_many_configs(work, jobs)
    rows = []
    k = 0
    for path, cfg in configs:
        for case in cases:
            for name in controllers:
                m = results[k].metrics
                k += 1
                rows.append({
                    "config": path.stem, "path": str(path), "name": cfg.name, "note": cfg.robustness.note,
                    "expect": cfg.robustness.expect, "controller": name, "case": case,
                    "steady_max_error_m": m["steady_max_error_m"], "bound_m": error_bound_m(cfg, name, case),
                    "paper_m": paper_figure_m(name, case),
                    "rms_error_m": m["rms_error_m"], "max_abs_command_v": m["max_abs_command_v"],
                    "valve_limit_v": m["valve_limit_v"],
                    "steady_saturated_fraction": m["steady_saturated_fraction"],
                    "limit_cycle": m["limit_cycle"], "runaway": m["runaway"], "diverged": m["diverged"],
                    "oscillation_frequency_hz": m["oscillation_frequency_hz"],
                })
    return judge(rows)


def run_many_configs(work, jobs: int | None):
    """``(cfg, controller, case, transport)`` runs, in worker processes when there is more than one core."""
    import os
    import time

    from runtime.sim.runs import _run_in_pool, _run_one

    jobs = jobs or min(len(work), os.cpu_count() or 1)
    wall0 = time.perf_counter()
    if jobs <= 1 or len(work) == 1:
        results = [_run_one(w) for w in work]
    else:  # sim --jobs's pool: Ctrl-C kills the workers at once, and they die with this process
        results = _run_in_pool(work, jobs)
    print(f"  {len(work)} run(s) in {time.perf_counter() - wall0:.1f} s wall ({jobs} process(es))", file=sys.stderr)
    return results


def _short(x) -> str:
    return f"{x:.1e}" if x else "—"


def format_rows(rows: list[dict]) -> str:
    head = (f"{'configuration':30s} {'ctrl':5s} {'case':>4s}  {'steady max |e|':>14s}  {'paper':>8s}  {'bound':>8s}  "
            f"{'ratio':>5s}  {'NN/ARC':>6s}  {'max |u|':>7s}  {'sat %':>5s}  {'cycle':>5s}  result")
    lines = [head, "-" * len(head)]
    for r in rows:
        bound = r["bound_m"]
        ratio = f"{r['steady_max_error_m'] / bound:5.2f}" if bound else "    —"
        nn = f"{r['arcnn_over_arc']:6.2f}" if r["arcnn_over_arc"] is not None else "     —"
        sat = r["steady_saturated_fraction"]
        sat_s = f"{100 * sat:5.1f}" if sat is not None else "    —"
        lines.append(
            f"{r['config'][:30]:30s} {r['controller']:5s} {r['case']:>4d}  {r['steady_max_error_m']:14.2e}  "
            f"{_short(r.get('paper_m')):>8s}  {_short(bound):>8s}  {ratio}  {nn}  {r['max_abs_command_v']:7.2f}  {sat_s}  "
            f"{('yes' if r['limit_cycle'] else 'no'):>5s}  "
            + ("PASS" if r["pass"] else "FAIL: " + "; ".join(r["reasons"])))
    n_pass = sum(r["pass"] for r in rows)
    lines.append("")
    lines.append(f"{n_pass} of {len(rows)} rows pass" + ("" if n_pass == len(rows) else
                                                          f"; failing: {len(rows) - n_pass}"))
    return "\n".join(lines)


def cmd_robustness(args) -> int:
    from runtime.config.tree import CONFIG_DIR
    from runtime.control.registry import CONTROLLERS
    from runtime.sim.commands import parse_list
    from runtime.sim.direct import CASES

    suite = Path(args.suite) if args.suite else CONFIG_DIR / "robustness"
    controllers = parse_list(args.controller, CONTROLLERS)
    cases = parse_list(args.case, CASES, int)
    rows = run_suite(suite, controllers, cases, args.jobs, "bus" if args.bus else "direct", args.duration_s,
                     getattr(args, "sets", None) or ())
    if args.json:
        jsonsafe.dump(rows, sys.stdout, indent=2)  # a runaway's inf: null (`runaway` says so)
        sys.stdout.write("\n")
    else:
        print(f"robustness suite {suite}: {len(rows)} rows "
              f"({len(rows) // max(1, len(controllers) * len(cases))} configurations × "
              f"{len(controllers)} controllers × {len(cases)} cases), transport {'bus' if args.bus else 'direct'}")
        print(format_rows(rows))
    return EXIT_OK if all(r["pass"] for r in rows) else EXIT_CHECK


def register(sub) -> None:
    """Add ``robustness`` to the CLI's subparsers (its code is imported when it runs)."""
    r = sub.add_parser("robustness", help="the robustness suite: every configuration × controller × case, "
                                          "one table with a pass mark per row")
    r.add_argument("--suite", default=None, help="directory of configuration files (default: configs/robustness)")
    r.add_argument("--controller", default="arcnn,arc", help="arcnn, arc, pid, all, or a comma list "
                                                             "(default: arcnn,arc)")
    r.add_argument("--case", default="all", help="1, 2, 3, 4, all, or a comma list")
    r.add_argument("--json", action="store_true", help="print the rows as JSON")
    r.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    r.add_argument("--duration-s", type=float, default=None, help="override sim.duration_s of every file")
    r.add_argument("--bus", action="store_true", help="over the in-process CAN bus (default: direct)")
    r.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override one value in every file of the suite (repeatable)")
    r.set_defaults(func=cmd_robustness)

"""What a closed-loop run is judged by: steady-window errors, commands, divergence.

The keys are the stable JSON of ``arcnn-hil sim --json`` (add, never rename).
"""
from __future__ import annotations

import math

import numpy as np

from plant_emulator.model import CASE_NAMES
from runtime.sim.steadiness import steady_window_checks

# The paper's steady maximum errors (Hu & Qiu 2016, figures 3-10); None where it gives a figure only.
PAPER_STEADY_MAX_ERROR_M = {
    ("arcnn", 1): 2.6e-4, ("arcnn", 2): 3e-4, ("arcnn", 3): 5e-4, ("arcnn", 4): 1e-3,
    ("arc", 1): 3.7e-4, ("arc", 2): None, ("arc", 3): 1.5e-3, ("arc", 4): 3.5e-3,
    ("pid", 1): 1.3e-2, ("pid", 2): 2.6e-2, ("pid", 3): None, ("pid", 4): None,
}


def compute_metrics(result, cfg) -> dict:
    """Metrics of one :class:`runtime.sim.direct.RunResult` under configuration ``cfg``."""
    t = result.column("t")
    err = result.column("error_m")
    u = result.column("command_v")
    finite = bool(np.all(np.isfinite(err)) and np.all(np.isfinite(u)))
    steady = t >= cfg.sim.steady_start_s - 1e-12
    e_ss = err[steady] if finite else np.array([np.inf])
    max_abs_u = float(np.max(np.abs(u))) if finite and len(u) else math.inf
    steady_max = float(np.max(np.abs(e_ss))) if e_ss.size else math.inf
    diverged = (not finite or float(np.max(np.abs(err))) > cfg.sim.divergence_error_m
                or max_abs_u > cfg.sim.divergence_command_v)
    paper = PAPER_STEADY_MAX_ERROR_M.get((result.controller, result.case))
    limit = command_limit_v(cfg, result.controller)
    steady_checks = steady_window_checks(t, err, u, cfg.loop.period_s, cfg.sim.steady_start_s, limit)
    runaway = bool(diverged)
    return {
        "controller": result.controller,
        "case": result.case,
        "case_name": CASE_NAMES[result.case],
        "transport": result.transport,
        "steady_max_error_m": steady_max,
        "rms_error_m": float(np.sqrt(np.mean(e_ss * e_ss))) if e_ss.size else math.inf,
        "max_abs_command_v": max_abs_u,
        # A runaway or a limit cycle (runtime/sim/steadiness.py): either way not a working loop.
        "diverged": runaway or steady_checks["limit_cycle"],
        "runaway": runaway,
        "paper_steady_max_error_m": paper,
        "ratio_to_paper": (steady_max / paper) if paper else None,
        # Over the whole run, start-up included (kept for old readers).
        "valve_saturated_fraction": float(np.mean(np.abs(u) >= limit * (1.0 - 1e-9))) if limit > 0 else 0.0,
        "valve_limit_v": limit,
        **steady_checks,
    }


def command_limit_v(cfg, controller: str) -> float:
    """The limit the command of ``controller`` saturates at: its own, else the plant's valve (0: none)."""
    c = cfg.controllers
    own = {"arcnn": c.arcnn.valve_limit_v, "arc": c.arc_effective().valve_limit_v,
           "pid": c.pid.valve_limit_v}.get(controller, 0.0)
    return own if own > 0.0 else cfg.plant.valve_input_limit_v

"""Closed loop in simulated time: the plant side and the controller side, one tick at a time.

The two sides are separate objects with the shape the CAN nodes wrap:

- :class:`PlantSide` (emulator): holds the valve command as a zero-order hold,
  advances the model one period and samples the sensors.
- :class:`ControlSide` (daemon): turns a sensor sample into a valve command
  (velocity observer when configured, then the controller).

:func:`simulate` joins them directly (``transport="direct"``) with a command
delay line of ``loop.command_delay_cycles``; the bus transport in
runtime/lockstep.py joins the very same objects through CAN frames.
"""
from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from plant_emulator.model import CASE_NAMES, DISTURBANCE_CASES, HydraulicAxis
from plant_emulator.sensors import SensorModel
from runtime.config import Config
from runtime.control.arcnn import ArcnnController
from runtime.control.pid import PidController
from runtime.control.velocity import VelocityObserver
from runtime.control.trajectories import Reference, make_trajectory
from runtime.steadiness import steady_window_checks

CONTROLLERS = ("arcnn", "arc", "pid")
CASES = (1, 2, 3, 4)

# The paper's steady maximum errors (spec §4 table); None where it gives a figure only.
PAPER_STEADY_MAX_ERROR_M = {
    ("arcnn", 1): 2.6e-4, ("arcnn", 2): 3e-4, ("arcnn", 3): 5e-4, ("arcnn", 4): 1e-3,
    ("arc", 1): 3.7e-4, ("arc", 2): None, ("arc", 3): 1.5e-3, ("arc", 4): 3.5e-3,
    ("pid", 1): 1.3e-2, ("pid", 2): 2.6e-2, ("pid", 3): None, ("pid", 4): None,
}

SIGNALS = ("t", "position_m", "reference_m", "error_m", "velocity_m_s", "p1_pa", "p2_pa",
           "command_v", "valve_input_v", "z1", "z2", "z3", "theta1", "theta2", "theta3",
           "theta4", "valve_gain_hat", "disturbance_true", "disturbance_estimate", "mass_hat")


def make_controller(cfg: Config, name: str):
    """A fresh controller of ``name`` (arcnn, arc, pid) for this configuration."""
    ref = Reference(make_trajectory(cfg.trajectory))
    ts = cfg.loop.period_s
    c = cfg.controllers
    d = cfg.loop.command_delay_cycles
    if name == "arcnn":
        return ArcnnController(c.arcnn, cfg.model, ref, ts, d)
    if name == "arc":
        return ArcnnController(c.arc_effective(), cfg.model, ref, ts, d)
    if name == "pid":
        return PidController(c.pid, ref, ts)
    raise ValueError(f"unknown controller {name!r}; choose from {CONTROLLERS}")


class PlantSide:
    """The emulated axis: ZOH valve command in, sensor sample out. Pure."""

    def __init__(self, cfg: Config, case: int):
        self.axis = HydraulicAxis(cfg.plant, case)
        self.sensors = SensorModel(cfg.sensors)
        self.period_s = cfg.loop.period_s
        self.case_fn = DISTURBANCE_CASES[case]
        self.command_v = 0.0

    def sample(self) -> tuple[float, float, float, float]:
        a = self.axis
        return self.sensors.sample(a.y, a.v, a.p1, a.p2)

    def advance(self, command_v: float) -> None:
        self.command_v = command_v
        self.axis.step(command_v, self.period_s)


class ControlSide:
    """Sensor sample in, valve command out: velocity source, then the controller. Pure."""

    def __init__(self, cfg: Config, controller_name: str):
        self.controller = make_controller(cfg, controller_name)
        vcfg = cfg.controllers.velocity
        self.observer = None
        if vcfg.source == "position":
            m = cfg.model
            self.observer = VelocityObserver(vcfg, cfg.loop.period_s, m.mass_kg, m.area1_m2, m.area2_m2)

    def reset(self, t0: float, position_m: float) -> None:
        self.controller.reset(t0, position_m)
        if self.observer is not None:
            self.observer.reset(position_m)

    def notice_gap(self, periods: int) -> None:
        """``periods`` samples were missed before the next :meth:`step`."""
        self.controller.notice_gap(periods)
        if self.observer is not None:
            self.observer.notice_gap(periods)

    def step(self, t: float, y: float, v: float, p1: float, p2: float) -> float:
        if self.observer is not None:
            v = self.observer.update(y, p1, p2)
        return self.controller.step(t, y, v, p1, p2)


@dataclass
class RunResult:
    controller: str
    case: int
    transport: str
    signals: np.ndarray  # rows: samples, columns: SIGNALS
    metrics: dict = field(default_factory=dict)
    wall_time_s: float = 0.0

    def column(self, name: str) -> np.ndarray:
        return self.signals[:, SIGNALS.index(name)]


def compute_metrics(result: RunResult, cfg: Config) -> dict:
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
        # A runaway or a limit cycle (runtime/steadiness.py): either way not a working loop.
        "diverged": runaway or steady_checks["limit_cycle"],
        "runaway": runaway,
        "paper_steady_max_error_m": paper,
        "ratio_to_paper": (steady_max / paper) if paper else None,
        # Over the whole run, start-up included (kept for old readers).
        "valve_saturated_fraction": float(np.mean(np.abs(u) >= limit * (1.0 - 1e-9))) if limit > 0 else 0.0,
        "valve_limit_v": limit,
        **steady_checks,
    }


def command_limit_v(cfg: Config, controller: str) -> float:
    """The limit the command of ``controller`` saturates at: its own, else the plant's valve (0: none)."""
    c = cfg.controllers
    own = {"arcnn": c.arcnn.valve_limit_v, "arc": c.arc_effective().valve_limit_v,
           "pid": c.pid.valve_limit_v}.get(controller, 0.0)
    return own if own > 0.0 else cfg.plant.valve_input_limit_v


class Recorder:
    """Preallocated signal table, one row per tick (the sim's, not the daemon's, recorder)."""

    def __init__(self, n: int):
        self.data = np.full((n, len(SIGNALS)), np.nan)
        self.k = 0

    def record(self, t, y, v, p1, p2, plant: PlantSide, ctrl, command_v) -> None:
        """One row: the plant's true state at the sample instant, and the controller's view."""
        a = plant.axis
        c = ctrl.controller
        th = c.theta_hat
        row = self.data[self.k]
        row[:] = (
            t, y, c.reference_position, y - c.reference_position, v, p1, p2,
            command_v, a.last_valve_input, c.z1, c.z2, c.z3,
            th[0] if th else np.nan, th[1] if th else np.nan, th[2] if th else np.nan,
            th[3] if th else np.nan, c.valve_gain_hat, plant.case_fn(0.0, y, v), c.disturbance_estimate,
            getattr(c, "mass_hat", np.nan),
        )
        self.k += 1


def simulate(cfg: Config, controller_name: str, case: int, transport: str | None = None) -> RunResult:
    """One closed-loop run of ``cfg.sim.duration_s``; ``transport`` defaults to ``cfg.sim.transport``."""
    transport = transport or cfg.sim.transport
    if transport != "direct":
        from runtime.lockstep import simulate_over_bus

        return simulate_over_bus(cfg, controller_name, case)
    wall0 = time.perf_counter()
    ts = cfg.loop.period_s
    n = int(round(cfg.sim.duration_s / ts))
    plant = PlantSide(cfg, case)
    ctrl = ControlSide(cfg, controller_name)
    ctrl.reset(0.0, plant.sample()[0])
    delay = deque([0.0] * cfg.loop.command_delay_cycles)
    rec = Recorder(n)
    limit_u = cfg.sim.divergence_command_v * 1e3
    axis = plant.axis
    for k in range(n):
        t = k * ts
        y, v, p1, p2 = axis.y, axis.v, axis.p1, axis.p2
        u = ctrl.step(t, *plant.sample())
        rec.record(t, y, v, p1, p2, plant, ctrl, u)
        if not math.isfinite(u) or abs(u) > limit_u:
            break  # diverged beyond any use: stop integrating garbage
        if delay:
            delay.append(u)
            u = delay.popleft()
        plant.advance(u)
    result = RunResult(controller_name, case, transport, rec.data[: rec.k] if rec.k == n else rec.data)
    result.metrics = compute_metrics(result, cfg)
    result.wall_time_s = time.perf_counter() - wall0
    result.metrics["wall_time_s"] = result.wall_time_s
    return result

"""Closed loop in simulated time: the plant side and the controller side, one tick at a time.

The two sides are separate objects with the shape the CAN nodes wrap:

- :class:`plant_emulator.side.PlantSide` (emulator): holds the valve command
  as a zero-order hold, advances the model one period and samples the sensors.
- :class:`runtime.node.control_side.ControlSide` (daemon): turns a sensor
  sample into a valve command (velocity observer when configured, then the
  controller).

:func:`simulate_direct` joins them directly (``transport="direct"``) with a command
delay line of ``loop.command_delay_cycles``; the bus transport in
runtime/sim/lockstep.py joins the very same objects through CAN frames.
"""
from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from plant_emulator.model import DISTURBANCE_CASES
from plant_emulator.side import PlantSide
from runtime.control.registry import CONTROLLERS
from runtime.node.control_side import ControlSide
from runtime.sim.metrics import compute_metrics

CASES = tuple(sorted(DISTURBANCE_CASES))

# Columns every run records; the controller adds its own (Controller.signal_names).
PLANT_SIGNALS = ("t", "position_m", "reference_m", "error_m", "velocity_m_s", "p1_pa", "p2_pa",
                 "command_v", "valve_input_v", "disturbance_true")

__all__ = ["CASES", "CONTROLLERS", "PLANT_SIGNALS", "RunResult", "Recorder", "simulate_direct", "finish"]


@dataclass
class RunResult:
    controller: str
    case: int
    transport: str
    signals: np.ndarray  # rows: samples, columns: ``columns``
    metrics: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    columns: tuple[str, ...] = PLANT_SIGNALS

    def column(self, name: str) -> np.ndarray:
        return self.signals[:, self.columns.index(name)]

    def has(self, name: str) -> bool:
        return name in self.columns


class Recorder:
    """Preallocated signal table, one row per tick; the controller says what it adds."""

    def __init__(self, n: int, controller):
        self.columns = PLANT_SIGNALS + tuple(controller.signal_names)
        self.data = np.full((n, len(self.columns)), np.nan)
        self.k = 0

    def record(self, t, y, v, p1, p2, plant: PlantSide, ctrl: ControlSide, command_v) -> None:
        """One row: the plant's true state at the sample instant, and the controller's view."""
        a = plant.axis
        c = ctrl.controller
        ref = c.reference_position
        row = self.data[self.k]
        row[: len(PLANT_SIGNALS)] = (t, y, ref, y - ref, v, p1, p2, command_v, a.last_valve_input,
                                     plant.case_fn(0.0, y, v))
        row[len(PLANT_SIGNALS):] = c.signal_values()
        self.k += 1

    def result(self, controller: str, case: int, transport: str) -> RunResult:
        n = len(self.data)
        data = self.data[: self.k] if self.k == n else self.data
        return RunResult(controller, case, transport, data, columns=self.columns)


def simulate_direct(cfg, controller_name: str, case: int) -> RunResult:
    """One closed-loop run of ``cfg.sim.duration_s``, plant and controller joined without a bus."""
    transport = "direct"
    wall0 = time.perf_counter()
    ts = cfg.loop.period_s
    n = int(round(cfg.sim.duration_s / ts))
    plant = PlantSide(cfg, case)
    ctrl = ControlSide(cfg, controller_name)
    ctrl.reset(0.0, plant.sample()[0])
    delay = deque([0.0] * cfg.loop.command_delay_cycles)
    rec = Recorder(n, ctrl.controller)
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
    result = finish(rec.result(controller_name, case, transport), cfg, wall0, ctrl.controller)
    if cfg.record.dir:  # `sim --out`: the run's record (runtime.sim.record)
        from runtime.sim.record import write_direct_record

        write_direct_record(cfg, result)
    return result


def finish(result: RunResult, cfg, wall0: float, controller=None) -> RunResult:
    """Metrics and wall time of a finished run (shared by both transports).

    ``controller``: checked to still be what its fused step was built from
    (runtime.control.fuse): a code change that rebinds a ``fixed_attributes``
    entry fails every simulation instead of computing with stale constants.
    """
    from runtime.control.fuse import fused_step_held

    if fused_step_held(controller) is False:
        raise RuntimeError(f"{type(controller).__name__}: a fixed attribute changed after its fused step was "
                           "built (fixed_attributes promises it never does): the run computed with the old value")
    result.metrics = compute_metrics(result, cfg)
    result.wall_time_s = time.perf_counter() - wall0
    result.metrics["wall_time_s"] = result.wall_time_s
    return result

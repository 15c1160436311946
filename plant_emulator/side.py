"""The plant side of a loop: ZOH valve command in, sensor sample out. Pure.

The emulator node wraps it on a bus; the direct simulation calls it itself.
"""
from __future__ import annotations

from plant_emulator.model import DISTURBANCE_CASES, HydraulicAxis
from plant_emulator.sensors import SensorModel


class PlantSide:
    """The emulated axis: ZOH valve command in, sensor sample out. Pure."""

    def __init__(self, cfg, case: int):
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

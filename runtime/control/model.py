"""What the controller knows of the axis (spec §1): its nominal model and the friction shape.

Pure: numbers only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from runtime.errors import fail

TWO_OVER_PI = 2.0 / math.pi
SF_SLOPE0 = TWO_OVER_PI * 1000.0  # Sf'(0); Sf'(v) = SF_SLOPE0 / (1 + (1000 v)²)


@dataclass(frozen=True)
class NominalModel:
    """What the controller knows of the axis (spec §1): everything but θ.

    Besides the paper's constants, what a rig engineer can tell the
    controller about the loop around it, separate from the emulator's true
    values in ``plant:``/``sensors:``/``loop:`` (docs/controller.md §6):

    - the valve spool: ``spool_order`` (``none``, ``first``, ``second``),
      ``spool_bandwidth_hz``, ``spool_damping`` (second order only);
    - ``sensor_latency_cycles`` (or ``sensor_latency_s``): how many loop
      periods old a sample is when it arrives;
    - ``command_delay_cycles`` (or ``command_delay_s``): how many periods
      after its computation a command starts acting on the valve; left out,
      the loop's own ``loop.command_delay_cycles``.

    Seconds are rounded to whole loop periods (:meth:`latency_cycles`,
    :meth:`delay_cycles`).
    """

    mass_kg: float = field(default=40.0, metadata={"range_open": (0.0, 1e5)})
    area1_m2: float = field(default=2e-4, metadata={"range_open": (0.0, 1.0)})
    area2_m2: float = field(default=2e-4, metadata={"range_open": (0.0, 1.0)})
    chamber1_dead_volume_m3: float = field(default=1e-3, metadata={"range_open": (0.0, 1.0)})
    chamber2_dead_volume_m3: float = field(default=1e-3, metadata={"range_open": (0.0, 1.0)})
    bulk_modulus_pa: float = field(default=2e8, metadata={"range_open": (0.0, 1e11)})
    flow_gain: float = field(default=4e-8, metadata={"range_open": (0.0, 1e-3)})
    supply_pressure_pa: float = field(default=7e6, metadata={"range_open": (0.0, 1e8)})
    return_pressure_pa: float = field(default=0.0, metadata={"range": (0.0, 1e7)})
    spool_order: str = field(default="none", metadata={"choices": ("none", "first", "second")})
    spool_bandwidth_hz: float = field(default=200.0, metadata={"range_open": (0.0, 1e5)})
    spool_damping: float = field(default=0.7, metadata={"range_open": (0.0, 10.0)})
    sensor_latency_cycles: int = field(default=0, metadata={"range": (0, 20)})
    sensor_latency_s: float | None = field(default=None, metadata={"range": (0.0, 1.0)})
    command_delay_cycles: int | None = field(default=None, metadata={"range": (0, 20)})
    command_delay_s: float | None = field(default=None, metadata={"range": (0.0, 1.0)})

    def __post_init__(self) -> None:
        # As plant.return_pressure_pa: the rig estimator's g3 takes the root of (Ps - Pr) / 2.
        if self.return_pressure_pa >= self.supply_pressure_pa:
            fail("return_pressure_pa", f"{self.return_pressure_pa!r}; allowed [0, supply_pressure_pa = "
                 f"{self.supply_pressure_pa!r}) Pa: must be below supply_pressure_pa")
        if self.sensor_latency_s is not None and self.sensor_latency_cycles:
            fail("sensor_latency_s", "give sensor_latency_cycles or sensor_latency_s, not both")
        if self.command_delay_s is not None and self.command_delay_cycles is not None:
            fail("command_delay_s", "give command_delay_cycles or command_delay_s, not both")

    def latency_cycles(self, period_s: float) -> int:
        """Told sensor latency in whole loop periods."""
        if self.sensor_latency_s is not None:
            return int(round(self.sensor_latency_s / period_s))
        return self.sensor_latency_cycles

    def delay_cycles(self, period_s: float, loop_delay_cycles: int) -> int:
        """Told command delay in whole loop periods (the loop's own when not told)."""
        if self.command_delay_s is not None:
            return int(round(self.command_delay_s / period_s))
        if self.command_delay_cycles is not None:
            return self.command_delay_cycles
        return loop_delay_cycles


def assign_geometry(ctrl, model: NominalModel) -> None:
    """The nominal constants both ARC/ARCNN designs read, as plain attributes of ``ctrl`` (read once,
    at construction, so that ``step`` never looks into the config)."""
    ctrl.a1, ctrl.a2 = model.area1_m2, model.area2_m2
    ctrl.v01, ctrl.v02 = model.chamber1_dead_volume_m3, model.chamber2_dead_volume_m3
    ctrl.be = model.bulk_modulus_pa
    ctrl.ps, ctrl.pr = model.supply_pressure_pa, model.return_pressure_pa
    ctrl.g = model.flow_gain

"""What the controller knows of the axis (spec §1): its nominal model and the friction shape.

Pure: numbers only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

TWO_OVER_PI = 2.0 / math.pi
SF_SLOPE0 = TWO_OVER_PI * 1000.0  # Sf'(0); Sf'(v) = SF_SLOPE0 / (1 + (1000 v)²)


@dataclass(frozen=True)
class NominalModel:
    """What the controller knows of the axis (spec §1): everything but θ."""

    mass_kg: float = field(default=40.0, metadata={"range_open": (0.0, 1e5)})
    area1_m2: float = field(default=2e-4, metadata={"range_open": (0.0, 1.0)})
    area2_m2: float = field(default=2e-4, metadata={"range_open": (0.0, 1.0)})
    chamber1_dead_volume_m3: float = field(default=1e-3, metadata={"range_open": (0.0, 1.0)})
    chamber2_dead_volume_m3: float = field(default=1e-3, metadata={"range_open": (0.0, 1.0)})
    bulk_modulus_pa: float = field(default=2e8, metadata={"range_open": (0.0, 1e11)})
    flow_gain: float = field(default=4e-8, metadata={"range_open": (0.0, 1e-3)})
    supply_pressure_pa: float = field(default=7e6, metadata={"range_open": (0.0, 1e8)})
    return_pressure_pa: float = field(default=0.0, metadata={"range": (0.0, 1e7)})

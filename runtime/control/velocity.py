"""Velocity from position, for rigs without a velocity sensor (pure math).

A third-order tracking observer::

    x̂' = v̂ + l1·e,   v̂' = a_ff + b̂ + l2·e,   b̂' = l3·e,   e = y − x̂

with all three poles at ``-ω`` (``l1 = 3ω, l2 = 3ω², l3 = ω³``).  A second-
order observer lags a sinusoid's velocity by ``2ζ·ẍ/ω`` (8 mm/s at 1 m/s², 40
Hz): too much for a controller whose gain on velocity error is ~10⁴ N/(m/s).
``a_ff`` is an optional acceleration feed-forward from the measured chamber
pressures, ``(A1·P1 − A2·P2)/m``; ``b̂`` then only has to track what that model
leaves out (friction, damping), so the same ω gives less lag.
Forward Euler at the sample period (ω·Ts ≪ 1 at the defaults).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class VelocityConfig:
    """``source: measured`` uses the velocity frame; ``position`` estimates it."""

    source: str = field(default="measured", metadata={"choices": ("measured", "position")})
    bandwidth_hz: float = field(default=40.0, metadata={"range_open": (0.0, 1e5)})
    pressure_feedforward: bool = False


class VelocityObserver:
    def __init__(self, cfg: VelocityConfig, period_s: float, mass_kg: float, area1_m2: float,
                 area2_m2: float):
        w = 2.0 * math.pi * cfg.bandwidth_hz
        self.l1, self.l2, self.l3 = 3.0 * w, 3.0 * w * w, w * w * w
        self.ts = period_s
        self.ff = cfg.pressure_feedforward
        self.inv_m = 1.0 / mass_kg
        self.a1, self.a2 = area1_m2, area2_m2
        self.reset(0.0)

    def reset(self, position_m: float) -> None:
        self.x = position_m
        self.v = 0.0
        self.b = 0.0

    def notice_gap(self, periods: int) -> None:
        """Samples were missed: carry the state across the gap before the next update."""
        dt = periods * self.ts
        self.x += dt * self.v + 0.5 * dt * dt * self.b
        self.v += dt * self.b

    def update(self, y: float, p1: float, p2: float) -> float:
        """Velocity at this sample from its position (and pressures). Real-time safe.

        Predict from the previous sample, then correct with this one, so the
        estimate belongs to the sample's instant, not to the next.
        """
        ts = self.ts
        acc = (self.a1 * p1 - self.a2 * p2) * self.inv_m if self.ff else 0.0
        a = acc + self.b
        x = self.x + ts * self.v + 0.5 * ts * ts * a
        v = self.v + ts * a
        e = y - x
        self.x = x + ts * self.l1 * e
        self.v = v + ts * self.l2 * e
        self.b += ts * self.l3 * e
        return self.v

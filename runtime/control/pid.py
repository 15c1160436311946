"""The paper's PID baseline on the position error.

Pure math: numbers in, numbers out.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from runtime.control.trajectories import Reference

@dataclass(frozen=True)
class PidConfig:
    """PID on ``e = x1d - x1`` (V/m, V/(m·s), V/(m/s)); the paper's gains by default.

    ``velocity_feedforward_v_per_m_s`` adds ``kff·ẋ1d``: the command a
    flow-controlled valve needs for the reference velocity (about
    ``A/(g·√(Ps/2))`` per m/s; the rig baseline's, docs/controller.md §9).
    The paper's PID has none (0).
    """

    kp: float = field(default=200.0, metadata={"range": (0.0, 1e9)})
    ki: float = field(default=0.0, metadata={"range": (0.0, 1e9)})
    kd: float = field(default=50.0, metadata={"range": (0.0, 1e9)})
    integral_limit_v: float = field(default=10.0, metadata={"range": (0.0, 1e6)})
    velocity_feedforward_v_per_m_s: float = field(default=0.0, metadata={"range": (0.0, 1e6)})
    valve_limit_v: float = field(default=0.0, metadata={"range": (0.0, 1000.0)})


class PidController:
    """The paper's baseline: ``u = kp·e + ki·∫e + kd·ė (+ kff·ẋ1d)`` with ``e = x1d − x1``.

    Gains are read from ``cfg`` once, at construction.
    """

    name = "pid"
    signal_names = ("z1", "integral_v")

    def __init__(self, cfg: PidConfig, reference: Reference, period_s: float):
        self.cfg = cfg
        self.reference = reference
        self.ts = period_s
        self._kp, self._ki, self._kd = cfg.kp, cfg.ki, cfg.kd
        self._kff = cfg.velocity_feedforward_v_per_m_s
        self._integral_limit = cfg.integral_limit_v
        self._valve_limit = cfg.valve_limit_v
        self.reset(0.0, 0.0)

    def reset(self, t0: float, position_m: float) -> None:
        self.reference.restart(t0, position_m)
        self.integral = 0.0
        self.z1 = self.z2 = self.z3 = 0.0
        self.reference_position = position_m
        self.raw_command = 0.0
        self.saturated = False

    def notice_gap(self, periods: int) -> None:
        """Missed samples: nothing to restart (no filters; the integral is per sample)."""

    def step(self, t: float, x1: float, x2: float, p1: float, p2: float) -> float:
        """Valve command (V). Real-time safe."""
        yd, yd1, _, _ = self.reference.eval(t)
        e = yd - x1
        ed = yd1 - x2
        ki = self._ki
        if ki > 0.0:
            lim_i = self._integral_limit
            x = self.integral + ki * e * self.ts
            self.integral = -lim_i if x < -lim_i else (lim_i if x > lim_i else x)
        u_raw = self._kp * e + self.integral + self._kd * ed
        if self._kff:
            u_raw += self._kff * yd1
        lim = self._valve_limit
        u = (-lim if u_raw < -lim else (lim if u_raw > lim else u_raw)) if lim > 0.0 else u_raw
        self.z1 = -e
        self.raw_command = u_raw
        self.saturated = u != u_raw
        self.reference_position = yd
        return u

    def signal_values(self) -> tuple[float, ...]:
        return (self.z1, self.integral)

    def diagnostics(self) -> dict:
        return {"z1": self.z1, "integral": self.integral, "saturated": self.saturated}

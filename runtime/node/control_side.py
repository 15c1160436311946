"""The controller side of a loop: sensor sample in, valve command out. Pure.

Velocity source (measured, or observed from position when configured), then
the registered controller.  The CAN node, lockstep and the direct simulation
all drive this one object.
"""
from __future__ import annotations

import math

from runtime.control.registry import make_controller
from runtime.control.velocity import VelocityObserver

_NAN = math.nan


class ControlSide:
    """Sensor sample in, valve command out: velocity source, then the controller. Pure."""

    def __init__(self, cfg, controller_name: str):
        self.controller = make_controller(cfg, controller_name)
        self.errors = 0  # steps whose arithmetic raised (see step)
        self.last_error: BaseException | None = None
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
        """The valve command for this sample; NaN if the controller's arithmetic failed.

        A controller that raises an arithmetic error (a division by a zero it did
        not foresee, an overflow) on some sample must not take the loop down: its
        command is NaN, which the supervisor latches as NONFINITE_COMMAND (valve to
        the safe command) and a simulation ends as diverged.  The error is kept in
        :attr:`last_error` and counted in :attr:`errors` for the summary.
        """
        try:
            if self.observer is not None:
                v = self.observer.update(y, p1, p2)
            return self.controller.step(t, y, v, p1, p2)
        except (ArithmeticError, ValueError) as exc:
            self.errors += 1
            self.last_error = exc
            return _NAN

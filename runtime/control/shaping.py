"""Loop shaping of the ARC/ARCNN gains against the told spool and delays (docs/controller.md §5).

Pure math, set-up only.
"""
from __future__ import annotations

import math


def loop_gain_scale(cfg, model, spool, period_s: float,
                    unbridged_delay_cycles: float) -> float:
    """Factor (≤ 1) on k1, k2, k3 that keeps the force loop's phase margin (docs/controller.md §5).

    The command feeds the measured force back with a gain of about
    ``ωF = k1 + k2/m + k3`` (rad/s): through ``−k3·z3`` and through
    ``∂α2/∂x2·ẋ2hat``, ``∂α2/∂x2 ≈ −(m·k1 + k2)``.  That loop sees the spool
    lag and the delays the predictor does not bridge (plus half a period of
    zero-order hold).  ``ωF`` is lowered until ``90° − spool lag − ωF·τ``
    reaches ``force_loop_phase_margin_deg``.
    """
    pm = cfg.force_loop_phase_margin_deg
    if pm <= 0.0:
        return 1.0
    wf = cfg.k1 + cfg.k2 / model.mass_kg + cfg.k3
    tau = (unbridged_delay_cycles + 0.5) * period_s
    budget = math.radians(90.0 - pm)

    def lag(w: float) -> float:
        return spool.phase_lag_rad(w) + w * tau

    if lag(wf) <= budget:
        return 1.0
    lo, hi = 0.0, wf
    for _ in range(60):  # bisection: the lag grows with ω
        mid = 0.5 * (lo + hi)
        if lag(mid) <= budget:
            lo = mid
        else:
            hi = mid
    return lo / wf

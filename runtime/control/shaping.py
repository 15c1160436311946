"""Loop shaping of the ARC/ARCNN gains against the told spool and delays (docs/controller.md §5).

Pure math, set-up only.
"""
from __future__ import annotations

import math


GAIN_MARGIN = 2.0  # 6 dB at the force loop's phase crossover


def loop_gain_scale(cfg, model, spool, period_s: float, unbridged_delay_cycles: float) -> float:
    """Factor (≤ 1) on k1, k2, k3 that keeps the force loop's margins (docs/controller.md §5).

    The command feeds the measured force back with a gain of about
    ``ωF = k1 + k2/m + k3`` (rad/s): through ``−k3·z3`` and through
    ``∂α2/∂x2·ẋ2hat``, ``∂α2/∂x2 ≈ −(m·k1 + k2)``.  That loop,
    ``L(s) ≈ (ωF/s)·S(s)·e^(−sτ)``, sees the spool ``S`` and the delays the
    predictor does not bridge (plus half a period of zero-order hold) in τ.
    ``ωF`` is lowered until the phase margin ``90° − ∠S(ωF) − ωF τ`` reaches
    ``force_loop_phase_margin_deg`` and the gain margin at the phase
    crossover is at least :data:`GAIN_MARGIN` (a lightly damped spool has a
    resonant peak there that the phase margin alone does not see).
    """
    pm = cfg.force_loop_phase_margin_deg
    if pm <= 0.0:
        return 1.0
    wf = cfg.k1 + cfg.k2 / model.mass_kg + cfg.k3
    tau = (unbridged_delay_cycles + 0.5) * period_s
    budget = math.radians(90.0 - pm)

    def lag(w: float) -> float:
        return spool.phase_lag_rad(w) + w * tau

    def bisect(ok, hi: float) -> float:
        """Largest ω in (0, hi] with ok(ω), for ok true below and false above (monotone)."""
        if ok(hi):
            return hi
        lo = 0.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if ok(mid):
                lo = mid
            else:
                hi = mid
        return lo

    w_pm = bisect(lambda w: lag(w) <= budget, wf)
    # Phase crossover: the lag reaches 90° (the integrator brings the other 90°).
    w180 = bisect(lambda w: lag(w) < 0.5 * math.pi, 1e3 / period_s)
    w_gm = w180 / (GAIN_MARGIN * spool.gain(w180))
    return min(wf, w_pm, w_gm) / wf

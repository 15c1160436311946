"""The indirect estimator of the rig ARCNN (docs/controller.md §3).

Pure math, real-time safe: all state preallocated.
"""
from __future__ import annotations

import math

from runtime.control.model import NominalModel

_sqrt = math.sqrt
_atan = math.atan


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


LEAKAGE_UNIT = 1e-12  # θ4 is estimated in units of 1e-12 m⁵/(N·s) to keep regressors of order one


class IndirectEstimator:
    """Estimates from filtered prediction errors (the rig design; docs/controller.md §3).

    Force equation ``m·ẋ2 − x3 = −θ1·x2 − θ2·Sf(x2) − θ3`` and pressure
    equation ``ẋ3 + fc = g3·(θ5·u + Wᵀh) − θ4·fu``, both passed through a
    first-order filter so that no measured signal is differentiated, then a
    normalised gradient with projection per equation.  Nothing here depends
    on z2 or z3, which is the point: the delayed loop cannot feed its own
    error back through the estimates.

    The discrete form is exact, not an approximation of the continuous one:
    the filtered backward difference ``F[(x_k − x_{k−1})/Ts]`` equals
    ``c·(x_k − F[x]_k)`` with ``c = a/((1−a)·Ts)`` for the filter
    ``F[s]_k = F[s]_{k−1} + a·(s_k − F[s]_{k−1})``, and the right-hand sides
    are fed as the mean of the sample's two ends (trapezoid), which is what a
    backward difference over one sample measures.  The command paired with a
    sample's pressure change is the one that was acting on the valve then.
    Real-time safe: all state preallocated.

    Both per-sample methods keep their filter states in locals and write each
    back once; constants (``m·c``, ``1/μ``, bounds in the scaled θ4 unit, …)
    are formed here, each exactly as the update used to form it, so the
    results are the same to the last bit.
    """

    def __init__(self, cfg, model: NominalModel, n_weights: int, period_s: float,
                 command_delay_cycles: int):
        lam = cfg.estimator_filter_rad_s
        self.a = 1.0 - math.exp(-lam * period_s)
        self.cd = self.a / ((1.0 - self.a) * period_s)
        self.ts = period_s
        self.m = model.mass_kg
        half = 0.5 * (model.supply_pressure_pa - model.return_pressure_pa)
        r = math.sqrt(half)
        # g3 at the balanced state: scales the pressure equation to volts.
        self.g3n = (model.area1_m2 * r / model.chamber1_dead_volume_m3
                    + model.area2_m2 * r / model.chamber2_dead_volume_m3) * model.flow_gain * model.bulk_modulus_pa
        self.force_gain = cfg.estimator_force_gain
        self.P = [0.0] * 9
        self.forget = 1.0 - period_s / cfg.estimator_memory_s
        self.p_trace_max = 10.0 * sum(cfg.estimator_force_gain)
        self.flow_gain = cfg.estimator_network_gain
        self.flow_p0 = cfg.estimator_valve_gain_p0
        self.leak_p0 = cfg.estimator_leakage_p0
        self.Q = [0.0] * 3
        self.w_keep = 1.0 - cfg.estimator_network_leakage * period_s
        self.q_trace_max = 10.0 * (self.flow_p0 + self.leak_p0)
        self.nu = cfg.estimator_normalisation
        self.n = n_weights
        self.g3hf = [0.0] * n_weights
        self.prev_g3h = [0.0] * n_weights  # ½·g3·h of the previous sample
        # Commands in flight: the one acting on the valve now was sent
        # ``command_delay_cycles`` samples before the previous one.
        self.pending = [0.0] * (command_delay_cycles + 1)
        self.head = 0
        # Per-sample constants.
        self._mcd = self.m * self.cd
        self._inv_mu = 1.0 / self.forget
        self._inv_ts = 1.0 / self.ts
        self._inv_g3n = 1.0 / self.g3n
        self._kw_gain = self.flow_gain * self.ts
        self._index = range(n_weights)
        # Projection bounds of the pressure equation: θ4 (in LEAKAGE_UNIT), θ5 and Ŵ.
        kv_lo, kv_hi = ((cfg.valve_gain_min, cfg.valve_gain_max) if cfg.valve_gain_adaptation
                        else (cfg.valve_gain_init, cfg.valve_gain_init))
        self._flow_bounds = (cfg.theta_min[3] / LEAKAGE_UNIT, cfg.theta_max[3] / LEAKAGE_UNIT, kv_lo, kv_hi,
                             cfg.network.weight_min, cfg.network.weight_max)
        self.reset()

    def reset(self) -> None:
        self.restart()
        self.pending[:] = [0.0] * len(self.pending)
        self.head = 0
        self.force_error = 0.0
        self.flow_error = 0.0
        g = self.force_gain
        self.P[:] = [g[0], 0.0, 0.0, 0.0, g[1], 0.0, 0.0, 0.0, g[2]]
        self.Q[:] = [self.flow_p0, 0.0, self.leak_p0]

    def restart(self) -> None:
        """Restart the filters from the next sample; estimates and covariances are kept.

        For missed samples: the filtered regressions assume one period between
        samples, and zero filter states with the derivative filters started
        at the next sample keep both sides of each filtered equation consistent.
        """
        self.force_started = False
        self.flow_started = False
        self.x2d = self.x2f = self.x3f = self.sff = self.onef = 0.0
        self.prev_x2 = self.prev_x3 = self.prev_sf = 0.0
        self.x3d = self.fcf = self.g3uf = self.fuf = 0.0
        self.prev_fc = self.prev_fu = self.prev_g3 = 0.0
        self.g3hf[:] = [0.0] * self.n
        self.prev_g3h[:] = [0.0] * self.n

    def acting_command(self) -> float:
        """The command that drove the valve over the last sample."""
        return self.pending[self.head]

    def push_command(self, u: float) -> None:
        self.pending[self.head] = u
        self.head = (self.head + 1) % len(self.pending)

    def force_rates(self, x2: float, x3: float, sf: float, th0: float, th1: float,
                    th2: float) -> tuple[float, float, float]:
        """Rates of θ̂1..θ̂3 (before projection) from the force equation."""
        if not self.force_started:
            self.force_started = True
            self.x2d = x2
            self.prev_x2, self.prev_x3, self.prev_sf = x2, x3, sf
            return 0.0, 0.0, 0.0
        a = self.a
        x2d = self.x2d
        x2d += a * (x2 - x2d)
        x2f = self.x2f
        x2f += a * (0.5 * (x2 + self.prev_x2) - x2f)
        x3f = self.x3f
        x3f += a * (0.5 * (x3 + self.prev_x3) - x3f)
        sff = self.sff
        sff += a * (0.5 * (sf + self.prev_sf) - sff)
        onef = self.onef
        onef += a * (1.0 - onef)
        self.x2d, self.x2f, self.x3f, self.sff, self.onef = x2d, x2f, x3f, sff, onef
        self.prev_x2, self.prev_x3, self.prev_sf = x2, x3, sf
        p0, p1, p2 = -x2f, -sff, -onef
        y = self._mcd * (x2 - x2d) - x3f
        eps = y - (p0 * th0 + p1 * th1 + p2 * th2)
        self.force_error = eps
        # Recursive least squares with forgetting: B, Af and dn are nearly
        # collinear while |ẋ| stays away from zero, and a gradient law
        # converges along that direction in minutes; RLS does not care.
        # P is symmetric (row-major 3×3): read the upper triangle only.
        P = self.P
        P00, P01, P02, _, P11, P12, _, _, P22 = P
        q0 = P00 * p0 + P01 * p1 + P02 * p2
        q1 = P01 * p0 + P11 * p1 + P12 * p2
        q2 = P02 * p0 + P12 * p1 + P22 * p2
        den = self.forget + p0 * q0 + p1 * q1 + p2 * q2
        k0, k1, k2 = q0 / den, q1 / den, q2 / den
        inv_mu = self._inv_mu
        P00 = (P00 - k0 * q0) * inv_mu
        P01 = (P01 - k0 * q1) * inv_mu
        P02 = (P02 - k0 * q2) * inv_mu
        P11 = (P11 - k1 * q1) * inv_mu
        P12 = (P12 - k1 * q2) * inv_mu
        P22 = (P22 - k2 * q2) * inv_mu
        # Bounded covariance: forgetting must not blow P up while unexcited
        # (over the bound P keeps its previous value; `not >` keeps NaN semantics).
        if not P00 + P11 + P22 > self.p_trace_max:
            P[0] = P00
            P[1] = P[3] = P01
            P[2] = P[6] = P02
            P[4] = P11
            P[5] = P[7] = P12
            P[8] = P22
        inv_ts = self._inv_ts
        return k0 * eps * inv_ts, k1 * eps * inv_ts, k2 * eps * inv_ts

    def flow_update(self, x3: float, fc: float, fu: float, g3_acting: float, h, th4: float,
                    kv: float, w) -> tuple[float, float, float]:
        """New ``(θ̂4, θ̂5, Wᵀh)``; updates ``w`` in place (``Wᵀh`` with the new ``w``)."""
        index = self._index
        g3hf, prev_g3h = self.g3hf, self.prev_g3h
        if not self.flow_started:
            self.flow_started = True
            self.x3d = x3
            self.prev_fc, self.prev_fu, self.prev_g3 = fc, fu, g3_acting
            wh = 0.0
            g3_half = 0.5 * g3_acting
            for j in index:
                hj = h[j]
                prev_g3h[j] = g3_half * hj
                wh += w[j] * hj
            return th4, kv, wh
        a = self.a
        inv = self._inv_g3n
        u = self.pending[self.head]  # acting_command()
        x3d = self.x3d
        x3d += a * (x3 - x3d)
        fcf = self.fcf
        fcf += a * (0.5 * (fc + self.prev_fc) - fcf)
        fuf = self.fuf
        fuf += a * (0.5 * (fu + self.prev_fu) - fuf)
        g3uf = self.g3uf
        g3uf += a * (0.5 * (g3_acting + self.prev_g3) * u - g3uf)
        self.x3d, self.fcf, self.fuf, self.g3uf = x3d, fcf, fuf, g3uf
        self.prev_fc, self.prev_fu, self.prev_g3 = fc, fu, g3_acting
        y = (self.cd * (x3 - x3d) + fcf) * inv
        phi_u = g3uf * inv
        phi_l = -fuf * LEAKAGE_UNIT * inv
        th4s = th4 / LEAKAGE_UNIT
        pred = phi_u * kv + phi_l * th4s
        sq = phi_u * phi_u + phi_l * phi_l
        # One pass per node: filter the regressor g3·h_j (trapezoid), then add
        # its term to the prediction and to the normalisation.  prev_g3h holds
        # the previous sample's ½·g3·h_j: halving is exact in binary floating
        # point, so ½g3·h_j + ½g3'·h_j' is ½·(g3·h_j + g3'·h_j') to the bit.
        g3_half = 0.5 * g3_acting
        for j in index:
            gh = g3_half * h[j]
            f = g3hf[j]
            f += a * ((gh + prev_g3h[j]) - f)
            g3hf[j] = f
            prev_g3h[j] = gh
            pj = f * inv
            pred += pj * w[j]
            sq += pj * pj
        eps = y - pred
        self.flow_error = eps
        # θ̂5, θ̂4 by 2×2 least squares (fast, any scaling); Ŵ by normalised
        # gradient (slow).  Along a periodic orbit u is nearly a function of
        # the state, so one gradient law for all three lets Ŵ absorb a valve
        # gain error it cannot extrapolate; the split keeps the gain in θ̂5.
        Q = self.Q
        Q00, Q01, Q11 = Q
        q0 = Q00 * phi_u + Q01 * phi_l
        q1 = Q01 * phi_u + Q11 * phi_l
        den = self.forget + phi_u * q0 + phi_l * q1
        k0, k1 = q0 / den, q1 / den
        inv_mu = self._inv_mu
        Q00 = (Q00 - k0 * q0) * inv_mu
        Q01 = (Q01 - k0 * q1) * inv_mu
        Q11 = (Q11 - k1 * q1) * inv_mu
        if Q00 + Q11 <= self.q_trace_max:
            Q[0] = Q00
            Q[1] = Q01
            Q[2] = Q11
        lo4, hi4, lo5, hi5, wlo, whi = self._flow_bounds
        kv += k0 * eps
        kv = lo5 if kv < lo5 else (hi5 if kv > hi5 else kv)
        th4s += k1 * eps
        th4 = (lo4 if th4s < lo4 else (hi4 if th4s > hi4 else th4s)) * LEAKAGE_UNIT
        wh = 0.0
        if self.n:
            kw = self._kw_gain * eps / (1.0 + self.nu * (sq - phi_u * phi_u - phi_l * phi_l)) * inv
            # σ-modification: along an orbit where θ5·u and Wᵀh are nearly
            # collinear it hands back to θ̂5 what a constant gain explains.
            keep = self.w_keep
            for j in index:
                wj = keep * w[j] + kw * g3hf[j]
                wj = wlo if wj < wlo else (whi if wj > whi else wj)
                w[j] = wj
                wh += wj * h[j]
        return th4, kv, wh

"""The paper's ARCNN with its Lyapunov (direct) adaptation laws (spec §4, eq. 11–40).

Pure math, real-time safe :meth:`DirectArcnn.step`.  With ``network.channel:
force`` and the paper's settings this is spec §4 line by line
(tests/reference_arcnn.py is the same equations written independently, and
tests/test_reference_arcnn.py checks that both give the same commands).
Discrete time: each estimate is integrated with the sample period and
clipped to its bounds (eq. 11); the rate used in ``α̇2c`` is the one the
clipping lets through.

Speed (``step`` runs every sample in CPython): the configuration is read
once, here, into plain attributes and constant tuples that ``step`` unpacks
into locals; products of constants (``m·k1``, ``k1·k2``, ``A1²``, …) are
formed once.
"""
from __future__ import annotations

import math

from runtime.control.shaping import loop_gain_scale
from runtime.control.model import SF_SLOPE0, TWO_OVER_PI, NominalModel, assign_geometry
from runtime.control.network import RbfNetwork
from runtime.control.trajectories import Reference
from runtime.control.valve import SpoolModel, g3_of

_atan = math.atan


class DirectArcnn:
    """ARCNN (``network.channel: force``) or ARC (``none``) with the paper's laws."""

    name = "arcnn"
    signal_names = ("z1", "z2", "z3", "theta1", "theta2", "theta3", "theta4", "valve_gain_hat",
                    "disturbance_estimate")

    def __init__(self, cfg: "ArcnnConfig", model: NominalModel, reference: Reference, period_s: float):
        d = cfg.direct
        self.cfg = cfg
        self.reference = reference
        self.ts = period_s
        self.m = model.mass_kg
        assign_geometry(self, model)
        net = cfg.network
        self.net_channel = net.channel
        self.net = RbfNetwork(net) if net.channel == "force" else None
        if self.net is None:
            self.name = "arc"
        self.theta_hat = [0.0] * 4
        self.w_hat = [0.0] * (self.net.n if self.net else 0)
        self._w_next = [0.0] * len(self.w_hat)  # Ŵ after this sample's update
        self.w_lo, self.w_hi = net.weight_min, net.weight_max
        self.net_gain = d.network_gain
        # The direct design has no predictor: only the loop-shaping rule reads the delays.
        spool = SpoolModel(model.spool_order, model.spool_bandwidth_hz, model.spool_damping, period_s)
        delay = model.delay_cycles(period_s, 0) + model.latency_cycles(period_s)
        self.gain_scale = s = loop_gain_scale(cfg, model, spool, period_s, delay)
        m, k1, k2, k3 = self.m, s * cfg.k1, s * cfg.k2, s * cfg.k3
        self._gains = (k1, k2, k3, m, -m * k1, k1 * k2)
        self._geometry = (self.a1, self.a2, self.a1 * self.a1, self.a2 * self.a2, self.be, self.v01, self.v02)
        self._theta_bounds = tuple(cfg.theta_min) + tuple(cfg.theta_max)
        g = d.gamma
        self._gamma = (g[0], g[1], g[2], -g[3])
        self._valve_limit = cfg.valve_limit_v
        self._freeze = d.freeze_when_saturated
        self._kv_adapt = cfg.valve_gain_estimate
        self._kv_rate = period_s * d.valve_gain_gamma
        self._kv_bounds = (cfg.valve_gain_min, cfg.valve_gain_max)
        self.reset(0.0, 0.0)

    def reset(self, t0: float, position_m: float) -> None:
        """Start the reference at ``t0`` from ``position_m`` and restore initial estimates."""
        self.reference.restart(t0, position_m)
        self.theta_hat[:] = self.cfg.theta_init
        self.w_hat[:] = [self.cfg.network.initial_weight] * len(self.w_hat)
        self.valve_gain_hat = self.cfg.valve_gain_init
        self.mass_hat = self.m
        self.z1 = self.z2 = self.z3 = 0.0
        self.alpha2 = 0.0
        self.da_dt = self.da_dx1 = self.da_dx2 = 0.0
        self.disturbance_estimate = 0.0
        self.reference_position = position_m
        self.raw_command = 0.0
        self.saturated = False

    def notice_gap(self, periods: int) -> None:
        """Missed samples: the direct laws keep no filter state."""

    def step(self, t: float, x1: float, x2: float, p1: float, p2: float) -> float:
        """Valve command (V) for the measurement taken at ``t``. Real-time safe."""
        yd, yd1, yd2, yd3 = self.reference.eval(t)
        k1, k2, k3, m, neg_mk1, k1k2 = self._gains
        a1, a2, a1a1, a2a2, be, v01, v02 = self._geometry
        th = self.theta_hat
        th1, th2, th3, th4 = th
        v1 = v01 + a1 * x1
        v2 = v02 - a2 * x1
        x3 = a1 * p1 - a2 * p2
        pl = p1 - p2
        w = 1000.0 * x2
        sf = TWO_OVER_PI * _atan(w)
        dsf = SF_SLOPE0 / (1.0 + w * w)

        # Step 1 (position): z1, z2 and ẋ2eq (spec §4).
        z1 = x1 - yd
        e2 = x2 - yd1  # ż1, shared by z2 and ẋ2eq
        z2 = e2 + k1 * z1
        x2eq_dot = yd2 - k1 * e2

        # Network force Ŵᵀh and its gradient Ŵᵀ∂h/∂x1, Ŵᵀ∂h/∂x2 (eq. 18).
        net = self.net
        wh = wdh1 = wdh2 = 0.0
        if net is not None:
            net.evaluate(x1, x2, True)
            h, dh1, dh2 = net.h, net.dh1, net.dh2
            wv = self.w_hat
            for j in net._index:
                wj = wv[j]
                wh += wj * h[j]
                wdh1 += wj * dh1[j]
                wdh2 += wj * dh2[j]

        # Step 2 (virtual control α2, eq. 16) and its partial derivatives.
        th1x2 = th1 * x2
        th2sf = th2 * sf
        alpha2 = m * x2eq_dot + th1x2 + th2sf + th3 + wh - k2 * z2
        da_dx1 = wdh1 - k1k2
        da_dx2 = neg_mk1 + th1 + th2 * dsf + wdh2 - k2
        x2dot_hat = (x3 - th1x2 - th2sf - th3 - wh) / m
        z3 = x3 - alpha2
        da_dt = m * (yd3 + k1 * yd2) + k2 * (yd2 + k1 * yd1)

        fc = (a1a1 / v1 + a2a2 / v2) * be * x2
        fu = (a1 / v1 + a2 / v2) * be * pl

        # Adaptation τ1 = φ2·z2 + φ3·z3 (eq. 21, 32), projected (eq. 11).
        c = da_dx2 / m
        ts = self.ts
        lo1, lo2, lo3, lo4, hi1, hi2, hi3, hi4 = self._theta_bounds
        g1, g2, g3_gain, neg_g4 = self._gamma
        cz = c * z3 - z2
        r1 = g1 * x2 * cz
        r2 = g2 * sf * cz
        r3 = g3_gain * cz
        n4 = th4 + ts * (neg_g4 * fu * z3)
        rate4 = ((lo4 if n4 < lo4 else (hi4 if n4 > hi4 else n4)) - th4) / ts
        # The rate used in α̇2c is the one the projection lets through:
        # integrate, clip to the bounds, difference back.
        n1 = th1 + ts * r1
        n2 = th2 + ts * r2
        n3 = th3 + ts * r3
        rate1 = ((lo1 if n1 < lo1 else (hi1 if n1 > hi1 else n1)) - th1) / ts
        rate2 = ((lo2 if n2 < lo2 else (hi2 if n2 > hi2 else n2)) - th2) / ts
        rate3 = ((lo3 if n3 < lo3 else (hi3 if n3 > hi3 else n3)) - th3) / ts

        # Step 3: α̇2c (eq. 29) with ∂α2/∂θ̂·θ̂̇ and ∂α2/∂Ŵ·Ŵ̇ = hᵀŴ̇.
        alpha2c_dot = (da_dt + da_dx1 * x2 + da_dx2 * x2dot_hat
                       + x2 * rate1 + sf * rate2 + rate3)
        if net is not None:
            # Ŵ̇ = Γ2·((1/m)·∂α2/∂x2·z3 − z2)·h (eq. 39); projected weights kept for the update.
            tw = ts * (self.net_gain * cz)
            wlo, whi, wn = self.w_lo, self.w_hi, self._w_next
            acc = 0.0
            for j in net._index:
                wj = wv[j]
                hj = h[j]
                x = wj + tw * hj
                x = wlo if x < wlo else (whi if x > whi else x)
                wn[j] = x
                acc += hj * (x - wj)
            alpha2c_dot += acc / ts

        # Valve command (eq. 30); g3 for the sign of the command about to be
        # sent, which is the numerator's (g3 > 0, θ̂5 > 0).
        numerator = fc + th4 * fu + alpha2c_dot - k3 * z3
        g3 = g3_of(p1, p2, v1, v2, numerator >= 0.0, self.ps, self.pr, a1, a2, self.g, self.be)
        kv = self.valve_gain_hat
        u_raw = numerator / g3 / kv
        lim = self._valve_limit
        u = (-lim if u_raw < -lim else (lim if u_raw > lim else u_raw)) if lim > 0.0 else u_raw
        saturated = u != u_raw

        self.z1, self.z2, self.z3 = z1, z2, z3
        self.alpha2 = alpha2
        self.da_dt, self.da_dx1, self.da_dx2 = da_dt, da_dx1, da_dx2
        self.raw_command = u_raw
        self.saturated = saturated
        self.reference_position = yd
        if not (saturated and self._freeze):
            th[0] = th1 + ts * rate1
            th[1] = th2 + ts * rate2
            th[2] = th3 = th3 + ts * rate3
            th[3] = th4 + ts * rate4
            if net is not None:
                wv[:] = self._w_next
            if self._kv_adapt:
                x = kv + self._kv_rate * g3 * u * z3
                lo, hi = self._kv_bounds
                self.valve_gain_hat = lo if x < lo else (hi if x > hi else x)
        self.disturbance_estimate = wh + th3
        return u

    def signal_values(self) -> tuple[float, ...]:
        """The values of :attr:`signal_names` (allocates one tuple; recorder only)."""
        th = self.theta_hat
        return (self.z1, self.z2, self.z3, th[0], th[1], th[2], th[3], self.valve_gain_hat,
                self.disturbance_estimate)

    def diagnostics(self) -> dict:
        """A copy of the diagnostic state, for tools and records (allocates)."""
        return {
            "z1": self.z1, "z2": self.z2, "z3": self.z3,
            "theta_hat": list(self.theta_hat), "w_hat": list(self.w_hat),
            "valve_gain_hat": self.valve_gain_hat, "mass_hat": self.mass_hat,
            "disturbance_estimate": self.disturbance_estimate, "disturbance_unit": "N",
            "saturated": self.saturated, "gain_scale": self.gain_scale,
        }

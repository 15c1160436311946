"""The rig ARC/ARCNN: the paper's control law with indirect adaptation (docs/controller.md §2–§6).

Pure math, real-time safe :meth:`IndirectArcnn.step`.

Per sample:

1. the estimator (:class:`runtime.control.estimation.IndirectEstimator`)
   takes the sample: mass, θ1..θ3 from the force equation; θ5, θ4 from the
   pressure equation; the network from what those leave unexplained;
2. the predictor carries the sample over the told sensor latency (and, with
   ``indirect.predict: latency_and_delay``, the command delay) through the
   nominal model with the current estimates and the commands in flight;
3. the paper's control law (eq. 16, 29, 30) with the estimated mass, and the
   valve inversion ``u = (N/g3 − Ŵᵀh)/θ̂5``.

What runs is :meth:`IndirectArcnn.step` fused at construction
(:func:`runtime.control.fuse.fuse`): the same program with its helpers'
bodies written in place of their calls and the attributes listed in
``fixed_attributes`` read as values (``fused_step_source`` shows it).
"""
from __future__ import annotations

import math

from runtime.control.fuse import fuse, fused_assumptions_hold
from runtime.control.estimation import LEAKAGE_UNIT, IndirectEstimator
from runtime.control.shaping import loop_gain_scale
from runtime.control.model import SF_SLOPE0, TWO_OVER_PI, NominalModel, assign_geometry
from runtime.control.network import RbfNetwork
from runtime.control.trajectories import Reference
from runtime.control.valve import CommandHistory, g3_of, orifice_roots

_atan = math.atan
_sqrt = math.sqrt


class IndirectArcnn:
    """Rig ARCNN (``network.channel: input``) or rig ARC (``none``)."""

    name = "arcnn"
    signal_names = ("z1", "z2", "z3", "theta1", "theta2", "theta3", "theta4", "valve_gain_hat",
                    "disturbance_estimate", "mass_hat")
    # Set at construction and never rebound (lists are changed in place only): the fused step
    # takes their values (runtime.control.fuse), as the generated kernels take constants.
    fixed_attributes = frozenset((
        "k1", "k2", "k3", "a1", "a2", "v01", "v02", "be", "ps", "pr", "g", "ts", "_geometry", "estimator",
        "spool", "reference", "history", "net", "w_hat", "theta_hat", "_estimate_mass", "_m_nominal",
        "_inv_ts", "_observer_gain", "_observer_beta", "_observer_lag", "_spool_dynamic", "horizon",
        "latency", "delay", "_shift", "_da_dx1", "_valve_limit", "_activation"))

    def __init__(self, cfg: "ArcnnConfig", model: NominalModel, reference: Reference, period_s: float,
                 loop_delay_cycles: int = 0):
        ind = cfg.indirect
        self.cfg = cfg
        self.reference = reference
        self.ts = period_s
        assign_geometry(self, model)
        net = cfg.network
        self.net_channel = net.channel
        self.net = RbfNetwork(net) if net.channel == "input" else None
        if self.net is None:
            self.name = "arc"
        self.w_hat = [0.0] * (self.net.n if self.net else 0)
        self.theta_hat = [0.0] * 4
        self.latency = lat = model.latency_cycles(period_s)
        self.delay = dly = model.delay_cycles(period_s, loop_delay_cycles)
        self.horizon = {"none": 0, "latency": lat, "latency_and_delay": lat + dly}[ind.predict]
        self.history = CommandHistory(lat + dly + 1)
        self.estimator = IndirectEstimator(cfg, model, self.net, period_s, self.history, lat + dly + 1)
        self.spool = self.estimator.spool
        self._spool_dynamic = model.spool_order != "none"
        self.gain_scale = s = loop_gain_scale(cfg, model, self.spool, period_s, lat + dly - self.horizon)
        self.k1, self.k2, self.k3 = s * cfg.k1, s * cfg.k2, s * cfg.k3
        self._k1k2 = self.k1 * self.k2
        self._geometry = (self.a1, self.a2, self.a1 * self.a1, self.a2 * self.a2, self.be, self.v01, self.v02)
        self._valve_limit = cfg.valve_limit_v
        self._observer_gain = a = ind.pressure_observer_gain
        self._observer_beta = a * a / (2.0 - a)  # critically damped α-β pair
        # Bound once for step (each is the value step's own expression gave, computed the same way).
        self._estimate_mass = ind.estimate_mass
        self._m_nominal = model.mass_kg
        self._inv_ts = 1.0 / period_s
        self._shift = (self.horizon - lat) * period_s
        self._da_dx1 = -self._k1k2
        self._observer_lag = lat + dly + 1
        self._activation = self.net.make_activation() if self.net is not None else None
        self.reset(0.0, 0.0)
        self._fuse_step()

    def _fuse_step(self) -> None:
        """Bind :meth:`step` with its helpers written out (:func:`runtime.control.fuse.fuse`) as
        this controller's ``step``; ``fused_step_source`` is what runs (None: the plain step)."""
        fused, self.fused_step_source = fuse(type(self).step, self)
        if fused is not None:
            self.step = fused

    def fused_step_holds(self) -> bool:
        """False if the fused step no longer matches this controller (a ``fixed_attributes``
        entry was rebound since it was built; :func:`runtime.control.fuse.fused_assumptions_hold`)."""
        step = self.__dict__.get("step")
        return step is None or fused_assumptions_hold(step)

    # The generated activation and the fused step are bound to this controller's
    # objects: a copy or an unpickled controller makes its own (and the estimator
    # its kernels).
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_activation"] = None
        state.pop("step", None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if self.net is not None:
            self._activation = self.net.make_activation()
        self._fuse_step()

    def reset(self, t0: float, position_m: float) -> None:
        """Start the reference at ``t0`` from ``position_m`` and restore initial estimates."""
        self.reference.restart(t0, position_m)
        self.estimator.reset()
        self.history.reset()
        self.w_hat[:] = [0.0] * len(self.w_hat)
        self.mass_hat, th1, th2, th3 = self.estimator.force_estimates()
        self.valve_gain_hat, th4 = self.estimator.flow_estimates()
        self.theta_hat[:] = (th1, th2, th3, th4)
        self.z1 = self.z2 = self.z3 = 0.0
        self.alpha2 = 0.0
        self.da_dt = self.da_dx1 = self.da_dx2 = 0.0
        self.disturbance_estimate = 0.0
        self.reference_position = position_m
        self.raw_command = 0.0
        self.g3 = 0.0
        self.saturated = False
        self._observer_started = False
        self._x1_prev = self._x2_prev = self._p1_hat = self._p2_hat = self._wh_prev = 0.0
        self._b1 = self._b2 = 0.0

    def notice_gap(self, periods: int) -> None:
        """``periods`` samples were missed: restart the estimator's filters (estimates kept)."""
        self.estimator.restart()
        self._observer_started = False
        self._b1 = self._b2 = 0.0

    def _predict(self, x1: float, x2: float, p1: float, p2: float, m: float, th1: float, th2: float,
                 th3: float, th4: float, kv: float, wh: float, xs: float, xr: float, first: int,
                 steps: int) -> tuple[float, float, float, float, float, float]:
        """The state ``steps`` periods on, from the commands in flight. Real-time safe.

        Euler steps of one period of eq. 1–2 with the current estimates; the
        command acting over step ``i`` was sent ``first − i`` cycles ago; the
        opening is θ̂5 times the spool twin's position (``xs``, ``xr`` at the
        start; its mean over the step) plus the network's valve-input estimate.
        """
        ts = self.ts
        a1, a2, _, _, be, v01, v02 = self._geometry
        ps, pr, g = self.ps, self.pr, self.g
        sp = self.spool
        p00, p01, p10, p11 = sp._phi
        g0, g1 = sp._gam
        hist = self.history
        dynamic = self._spool_dynamic
        for i in range(steps):
            u = hist.sent(first - i)
            if dynamic:
                xs_new = p00 * xs + p01 * xr + g0 * u
                xr = p10 * xs + p11 * xr + g1 * u
                opening = kv * 0.5 * (xs + xs_new) + wh
                xs = xs_new
            else:
                opening = kv * u + wh
            r1, r2 = orifice_roots(p1, p2, opening >= 0.0, ps, pr)
            ctpl = th4 * (p1 - p2)
            dp1 = be / (v01 + a1 * x1) * (-a1 * x2 - ctpl + g * r1 * opening)
            dp2 = be / (v02 - a2 * x1) * (a2 * x2 + ctpl - g * r2 * opening)
            acc = (a1 * p1 - a2 * p2 - th1 * x2 - th2 * TWO_OVER_PI * _atan(1000.0 * x2) - th3) / m
            x1 += ts * x2 + 0.5 * ts * ts * acc
            x2 += ts * acc
            p1 += ts * dp1
            p2 += ts * dp2
            p1 = ps if p1 > ps else (pr if p1 < pr else p1)
            p2 = ps if p2 > ps else (pr if p2 < pr else p2)
        return x1, x2, p1, p2, xs, xr

    def step(self, t: float, x1: float, x2: float, p1: float, p2: float) -> float:
        """Valve command (V) for the sample received at ``t``. Real-time safe.

        Written for CPython's cost model (this runs at 1 kHz next to the bus
        and the plant): constants bound once at construction, the
        observer's one-period prediction reduced to the pressures it uses,
        nothing computed twice.  Every floating-point operation is the one the plain form
        would do, in the same order (tests/test_fingerprint.py holds the
        results to the bit).  An instance runs this fused with its helpers
        (module docstring; tests/test_control_kernels.py compares the two).
        """
        k1, k2, k3 = self.k1, self.k2, self.k3
        a1, a2, a1a1, a2a2, be, v01, v02 = self._geometry
        est = self.estimator
        wv = self.w_hat

        # 1. Estimates from the sample (all channels are equally old).
        v1 = v01 + a1 * x1
        v2 = v02 - a2 * x1
        x3 = a1 * p1 - a2 * p2
        pl = p1 - p2
        w1000 = 1000.0 * x2
        sf = TWO_OVER_PI * _atan(w1000)
        fc = (a1a1 / v1 + a2a2 / v2) * be * x2
        fu_per_pl = (a1 / v1 + a2 / v2) * be
        fu = fu_per_pl * pl
        m_old = self.mass_hat
        th = self.theta_hat
        th1_old, th2_old, th3_old = th[0], th[1], th[2]
        spool = self.spool
        xs_prev, xr_prev = spool.position, spool.rate
        # Also runs the network at (x1, x2) and returns Ŵᵀh with the updated weights.
        wh = est.update(x1, x2, x3, sf, fc, fu, p1, p2, v1, v2, wv)
        # est.force_estimates(), est.flow_estimates()
        if self._estimate_mass:
            m, th1, th2, th3 = est.force.theta
        else:
            m = self._m_nominal
            th1, th2, th3 = est.force.theta
        kv, th4 = est.flow.theta
        th4 = th4 * LEAKAGE_UNIT
        inv_ts = self._inv_ts
        rate_m = (m - m_old) * inv_ts
        rate1 = (th1 - th1_old) * inv_ts
        rate2 = (th2 - th2_old) * inv_ts
        rate3 = (th3 - th3_old) * inv_ts

        # 2. Pressures for the law: observed, so that pressure-sensor noise is
        # not fed back as force at the force loop's gain.  An α-β observer per
        # chamber: the model's one-period prediction from the last estimate
        # plus a flow-bias state (what the model misses: unmodelled flow, a
        # wrong θ̂5 early on), corrected by α and β of the innovation.
        lp = self._observer_gain
        if lp < 1.0:
            if self._observer_started:
                q1, q2 = self._predict_pressures(m, th4, kv, xs_prev, xr_prev)
                b1, b2 = self._b1, self._b2
                q1 += b1
                q2 += b2
                i1, i2 = p1 - q1, p2 - q2
                lb = self._observer_beta
                self._b1, self._b2 = b1 + lb * i1, b2 + lb * i2
                p1 = q1 + lp * i1
                p2 = q2 + lp * i2
                x3 = a1 * p1 - a2 * p2
                pl = p1 - p2
                fu = fu_per_pl * pl
            self._observer_started = True
            self._x1_prev, self._x2_prev, self._p1_hat, self._p2_hat, self._wh_prev = x1, x2, p1, p2, wh
        # 3. Bridge the told latency (and delay): the state when the command acts.
        horizon = self.horizon
        if horizon:
            x1, x2, p1, p2, _, _ = self._predict(x1, x2, p1, p2, m, th1, th2, th3, th4, kv, wh,
                                                 spool.position, spool.rate, self.latency + self.delay, horizon)
            v1 = v01 + a1 * x1
            v2 = v02 - a2 * x1
            x3 = a1 * p1 - a2 * p2
            pl = p1 - p2
            w1000 = 1000.0 * x2
            sf = TWO_OVER_PI * _atan(w1000)
            fc = (a1a1 / v1 + a2a2 / v2) * be * x2
            fu = (a1 / v1 + a2 / v2) * be * pl
            if self.net is not None:
                wh = self._activation(x1, x2, wv)
        ref = self.reference
        shift = self._shift  # the predicted state's instant, in loop time
        yd, yd1, yd2, yd3 = ref.eval(t + shift)
        dsf = SF_SLOPE0 / (1.0 + w1000 * w1000)

        # 4. The paper's law (eq. 16, 29, 30) with the estimated mass m̂.
        z1 = x1 - yd
        e2 = x2 - yd1
        z2 = e2 + k1 * z1
        x2eq_dot = yd2 - k1 * e2
        th1x2 = th1 * x2
        th2sf = th2 * sf
        alpha2 = m * x2eq_dot + th1x2 + th2sf + th3 - k2 * z2
        da_dx1 = self._da_dx1
        da_dx2 = -m * k1 + th1 + th2 * dsf - k2
        x2dot_hat = (x3 - th1x2 - th2sf - th3) / m
        z3 = x3 - alpha2
        da_dt = m * (yd3 + k1 * yd2) + k2 * (yd2 + k1 * yd1)
        # ∂α2/∂(m̂, θ̂1, θ̂2, θ̂3) = (ẋ2eq, x2, Sf, 1), times the estimates' motion.
        alpha2c_dot = (da_dt + da_dx1 * x2 + da_dx2 * x2dot_hat
                       + x2eq_dot * rate_m + x2 * rate1 + sf * rate2 + rate3)
        numerator = fc + th4 * fu + alpha2c_dot - k3 * z3
        # g3 for the sign of the command actually sent (spec §4): start from the
        # numerator's sign and re-evaluate once if the command comes out the
        # other way.  If neither direction is consistent, the request lies in
        # the flow map's jump at zero command (g3 differs by direction and
        # Ŵᵀh ≠ 0): the nearest the valve can give is no command at all.
        positive = numerator >= 0.0
        ps, pr = self.ps, self.pr
        g3 = g3_of(p1, p2, v1, v2, positive, ps, pr, a1, a2, self.g, be)
        u_raw = (numerator / g3 - wh) / kv
        if (u_raw >= 0.0) != positive:
            g3_other = g3_of(p1, p2, v1, v2, not positive, ps, pr, a1, a2, self.g, self.be)
            u_other = (numerator / g3_other - wh) / kv
            if (u_other >= 0.0) != positive:
                g3, u_raw = g3_other, u_other
            else:
                u_raw = 0.0
        lim = self._valve_limit
        u = (-lim if u_raw < -lim else (lim if u_raw > lim else u_raw)) if lim > 0.0 else u_raw
        self.history.push(u)

        self.z1, self.z2, self.z3 = z1, z2, z3
        self.alpha2 = alpha2
        self.da_dt, self.da_dx1, self.da_dx2 = da_dt, da_dx1, da_dx2
        self.raw_command = u_raw
        self.g3 = g3
        self.saturated = u != u_raw
        self.mass_hat = m
        self.valve_gain_hat = kv
        th[0] = th1
        th[1] = th2
        th[2] = th3
        th[3] = th4
        self.disturbance_estimate = wh
        # What the record compares the true position with: the reference at t.
        self.reference_position = yd if shift == 0.0 else ref.eval(t)[0]
        return u

    def _predict_pressures(self, m: float, th4: float, kv: float, xs: float, xr: float) -> tuple[float, float]:
        """The chamber pressures one period on from the observer's last state: ``_predict(…, steps=1)``'s
        ``p1``, ``p2`` (its positions are not needed and not computed). Real-time safe."""
        x1, x2, p1, p2, wh = self._x1_prev, self._x2_prev, self._p1_hat, self._p2_hat, self._wh_prev
        u = self.history.sent(self._observer_lag)  # the command acting over the last period
        if self._spool_dynamic:
            p00, p01, _, _, g0, _ = self.spool.coefficients
            xs_new = p00 * xs + p01 * xr + g0 * u
            opening = kv * 0.5 * (xs + xs_new) + wh
        else:
            opening = kv * u + wh
        ps, pr = self.ps, self.pr
        r1, r2 = orifice_roots(p1, p2, opening >= 0.0, ps, pr)
        a1, a2, _, _, be, v01, v02 = self._geometry
        g = self.g
        ctpl = th4 * (p1 - p2)
        dp1 = be / (v01 + a1 * x1) * (-a1 * x2 - ctpl + g * r1 * opening)
        dp2 = be / (v02 - a2 * x1) * (a2 * x2 + ctpl - g * r2 * opening)
        ts = self.ts
        p1 += ts * dp1
        p2 += ts * dp2
        p1 = ps if p1 > ps else (pr if p1 < pr else p1)
        p2 = ps if p2 > ps else (pr if p2 < pr else p2)
        return p1, p2

    def signal_values(self) -> tuple[float, ...]:
        """The values of :attr:`signal_names` (allocates one tuple; recorder only)."""
        th = self.theta_hat
        return (self.z1, self.z2, self.z3, th[0], th[1], th[2], th[3], self.valve_gain_hat,
                self.disturbance_estimate, self.mass_hat)

    def diagnostics(self) -> dict:
        """A copy of the diagnostic state, for tools and records (allocates)."""
        est = self.estimator
        return {
            "z1": self.z1, "z2": self.z2, "z3": self.z3,
            "theta_hat": list(self.theta_hat), "w_hat": list(self.w_hat),
            "mass_hat": self.mass_hat, "valve_gain_hat": self.valve_gain_hat,
            "disturbance_estimate": self.disturbance_estimate, "disturbance_unit": "V",
            "saturated": self.saturated, "gain_scale": self.gain_scale,
            "force_excitation": est.force.excitation, "flow_excitation": est.flow.excitation,
            "force_error": est.force_error, "flow_error": est.flow_error,
        }

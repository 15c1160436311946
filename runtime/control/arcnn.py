"""ARC and ARCNN for the valve-controlled cylinder (spec §4; design in docs/controller.md).

Pure math: every controller takes numbers and returns numbers, with no I/O,
no clock and no logging, so lockstep simulation, the real-time daemon and the
unit tests run the very same code.

One interface for all of them (the plant model has its twin)::

    ctrl.reset(t0, position_m)          # start the reference at the measured position
    u = ctrl.step(t, position_m, velocity_m_s, p1_pa, p2_pa)   # valve command (V)
    ctrl.z1, ctrl.z2, ctrl.z3, ctrl.theta_hat, ctrl.w_hat, ctrl.disturbance_estimate

``step`` is on the real-time path: it must not allocate beyond a few floats,
log or block.  Diagnostics are attributes updated in place; :meth:`diagnostics`
copies them into a dict for tools (not for the loop).

ARC is :class:`ArcnnController` with the network removed (``network.channel:
none``), so a comparison between the two differs in the network alone.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from runtime.control.estimation import IndirectEstimator
from runtime.control.model import NominalModel, SF_SLOPE0, TWO_OVER_PI
from runtime.control.network import NetworkConfig, RbfNetwork
from runtime.control.trajectories import Reference
from runtime.errors import fail

_exp = math.exp
_sqrt = math.sqrt
_atan = math.atan


@dataclass(frozen=True)
class ArcnnConfig:
    """Gains and adaptation of ARC/ARCNN; θ = [B, Af, dn, Ct] (spec §4)."""

    k1: float = field(default=250.0, metadata={"range_open": (0.0, 1e6)})
    k2: float = field(default=100.0, metadata={"range_open": (0.0, 1e7)})
    k3: float = field(default=50.0, metadata={"range_open": (0.0, 1e7)})
    theta_min: tuple[float, float, float, float] = (60.0, -20.0, -50.0, 4e-12)
    theta_max: tuple[float, float, float, float] = (100.0, 20.0, 50.0, 10e-12)
    theta_init: tuple[float, float, float, float] = (60.0, 0.0, 0.0, 4e-12)
    gamma: tuple[float, float, float, float] = (50.0, 20.0, 1e-15, 1e-10)
    # Valve-gain estimate θ̂5 (flow actually delivered per commanded volt).
    valve_gain_adaptation: bool = False
    valve_gain_init: float = field(default=1.0, metadata={"range_open": (0.0, 100.0)})
    valve_gain_min: float = field(default=0.2, metadata={"range_open": (0.0, 100.0)})
    valve_gain_max: float = field(default=2.0, metadata={"range_open": (0.0, 100.0)})
    valve_gain_gamma: float = field(default=0.0, metadata={"range": (0.0, 1e6)})
    # Stop integrating every estimate while the command sits on the valve limit.
    freeze_adaptation_when_saturated: bool = False
    # "direct": the paper's Lyapunov (tracking-error driven) laws, eq. 21/32/39.
    # "indirect": estimates from filtered prediction errors of the force and
    # pressure equations (docs/controller.md §3), independent of z2, z3.
    adaptation: str = field(default="direct", metadata={"choices": ("direct", "indirect")})
    # Indirect estimator: filter bandwidth λ (rad/s), normalised-gradient
    # gains for [θ1, θ2, θ3] (force equation) and for [θ5, θ4, Ŵ] (pressure
    # equation, regressors scaled to order one), and the normalisation ν.
    estimator_filter_rad_s: float = field(default=30.0, metadata={"range_open": (0.0, 1e5)})
    # Force equation: recursive least squares, initial covariance per
    # parameter and memory (forgetting time constant).
    estimator_force_gain: tuple[float, float, float] = (100.0, 100.0, 100.0)
    estimator_memory_s: float = field(default=5.0, metadata={"range_open": (0.0, 1e6)})
    # Pressure equation: least squares for θ̂5 and θ̂4 (initial covariances),
    # normalised gradient for Ŵ.
    estimator_valve_gain_p0: float = field(default=1.0, metadata={"range": (0.0, 1e6)})
    estimator_leakage_p0: float = field(default=1.0, metadata={"range": (0.0, 1e6)})
    estimator_network_gain: float = field(default=20.0, metadata={"range": (0.0, 1e6)})
    estimator_network_leakage: float = field(default=0.0, metadata={"range": (0.0, 1e3)})
    estimator_normalisation: float = field(default=1.0, metadata={"range": (0.0, 1e6)})
    valve_limit_v: float = field(default=0.0, metadata={"range": (0.0, 1000.0)})
    network: NetworkConfig = NetworkConfig()

    def __post_init__(self) -> None:
        for i in range(4):
            lo, hi, x0 = self.theta_min[i], self.theta_max[i], self.theta_init[i]
            if not lo <= x0 <= hi:
                fail("theta_init", f"component {i + 1} = {x0} outside [{lo}, {hi}]")
            if self.gamma[i] < 0.0:
                fail("gamma", f"component {i + 1} must be >= 0")
        if self.adaptation == "indirect" and self.network.channel == "force":
            fail("network.channel", "the indirect estimator observes the valve-input channel: use input or none")
        if not self.valve_gain_min <= self.valve_gain_init <= self.valve_gain_max:
            fail("valve_gain_init", f"outside [{self.valve_gain_min}, {self.valve_gain_max}]")


class ArcnnController:
    """Adaptive robust control with an optional RBF disturbance observer.

    With ``network.channel == "force"`` and the paper's settings this is
    spec §4 line by line.  ``input`` puts the network at the valve input
    (``ẋ3 = g3·(θ5·u + Wᵀh) − fc − θ4·fu``) together with the valve-gain
    estimate θ̂5; the derivation and its Lyapunov function are in
    docs/controller.md.  Discrete time: each estimate is integrated with the
    sample period and clipped to its bounds (spec eq. 11); the rate used in
    ``α̇2c`` is the one actually applied after clipping.

    Speed (``step`` runs every sample in CPython): the configuration is read
    once, here, into plain attributes and a few constant tuples that ``step``
    unpacks into locals; products of constants that the maths forms first
    (``m·k1``, ``k1·k2``, ``a1²``, …) are formed once.  Every floating-point
    operation is otherwise the one of the straightforward form, in the same
    order, so results do not change by a single bit.  ``cfg`` is therefore
    not re-read after construction.
    """

    name = "arcnn"
    signal_names = ("z1", "z2", "z3", "theta1", "theta2", "theta3", "theta4", "valve_gain_hat",
                    "disturbance_estimate")

    def __init__(self, cfg: ArcnnConfig, model: NominalModel, reference: Reference, period_s: float,
                 command_delay_cycles: int = 0):
        self.cfg = cfg
        self.reference = reference
        self.ts = period_s
        self.m = model.mass_kg
        self.a1 = model.area1_m2
        self.a2 = model.area2_m2
        self.v01 = model.chamber1_dead_volume_m3
        self.v02 = model.chamber2_dead_volume_m3
        self.be = model.bulk_modulus_pa
        self.g = model.flow_gain
        self.ps = model.supply_pressure_pa
        self.pr = model.return_pressure_pa
        net = cfg.network
        self.net_channel = net.channel
        self.net = RbfNetwork(net) if net.channel != "none" else None
        self.net_gain = net.gain
        self.w_lo, self.w_hi = net.weight_min, net.weight_max
        if self.net is None:
            self.name = "arc"
        self.theta_hat = [0.0] * 4
        self.w_hat = [0.0] * (self.net.n if self.net else 0)
        self._w_next = [0.0] * len(self.w_hat)  # force channel: Ŵ after this sample's update
        self.indirect = cfg.adaptation == "indirect"
        self.estimator = (IndirectEstimator(cfg, model, len(self.w_hat), period_s, command_delay_cycles)
                          if self.indirect else None)
        kv_lo, kv_hi = ((cfg.valve_gain_min, cfg.valve_gain_max) if cfg.valve_gain_adaptation
                        else (cfg.valve_gain_init, cfg.valve_gain_init))
        self._bounds = (cfg.theta_min[3], cfg.theta_max[3], kv_lo, kv_hi, net.weight_min, net.weight_max)
        # Constants of step(), grouped as step() uses them.
        m, k1, k2, k3 = self.m, cfg.k1, cfg.k2, cfg.k3
        self._gains = (k1, k2, k3, m, -m * k1, k1 * k2)
        self._geometry = (self.a1, self.a2, self.a1 * self.a1, self.a2 * self.a2, self.be, self.v01, self.v02)
        self._theta_bounds = tuple(cfg.theta_min) + tuple(cfg.theta_max)
        self._gamma = (cfg.gamma[0], cfg.gamma[1], cfg.gamma[2], -cfg.gamma[3])
        self._force_net = net.channel == "force"
        self._input_net = net.channel == "input"
        self._valve_limit = cfg.valve_limit_v
        self._freeze = cfg.freeze_adaptation_when_saturated
        self._kv_adapt = cfg.valve_gain_adaptation
        self._kv_rate = period_s * cfg.valve_gain_gamma
        self._kv_bounds = (cfg.valve_gain_min, cfg.valve_gain_max)
        self._w_rate = period_s * net.gain  # input channel: Ŵ̇·Ts = Ts·Γ·g3·z3·h
        self.reset(0.0, 0.0)

    def reset(self, t0: float, position_m: float) -> None:
        """Start the reference at ``t0`` from ``position_m`` and restore initial estimates."""
        self.reference.origin_s = t0
        self.reference.offset_m = position_m
        self.theta_hat[:] = self.cfg.theta_init
        self.w_hat[:] = [self.cfg.network.initial_weight] * len(self.w_hat)
        self.valve_gain_hat = self.cfg.valve_gain_init
        self.z1 = self.z2 = self.z3 = 0.0
        self.alpha2 = 0.0
        self.da_dt = self.da_dx1 = self.da_dx2 = 0.0
        self.disturbance_estimate = 0.0
        self.reference_position = position_m
        self.raw_command = 0.0
        self.saturated = False
        if self.estimator is not None:
            self.estimator.reset()

    def notice_gap(self, periods: int) -> None:
        """``periods`` samples were missed before the next :meth:`step` (docs/controller.md).

        The indirect estimator restarts its filters from the next sample
        (estimates and covariances kept); the direct laws keep no filter state.
        """
        if self.estimator is not None:
            self.estimator.restart()

    def _g3(self, p1: float, p2: float, v1: float, v2: float, opening_positive: bool) -> float:
        ps, pr = self.ps, self.pr
        if opening_positive:
            r1 = _sqrt(ps - p1) if p1 < ps else 0.0
            r2 = _sqrt(p2 - pr) if p2 > pr else 0.0
        else:
            r1 = _sqrt(p1 - pr) if p1 > pr else 0.0
            r2 = _sqrt(ps - p2) if p2 < ps else 0.0
        g3 = (self.a1 * r1 / v1 + self.a2 * r2 / v2) * self.g * self.be
        # A chamber at a pressure rail has no flow authority in this direction.
        return g3 if g3 > 1e-9 else 1e-9

    def step(self, t: float, x1: float, x2: float, p1: float, p2: float) -> float:
        """Valve command (V) for the measurement taken at ``t``. Real-time safe."""
        # Reference.eval without its call layer: the trajectory in loop time and position.
        ref = self.reference
        yd, yd1, yd2, yd3 = ref.trajectory.eval(t - ref.origin_s)
        yd += ref.offset_m
        k1, k2, k3, m, neg_mk1, k1k2 = self._gains
        a1, a2, a1a1, a2a2, be, v01, v02 = self._geometry
        th = self.theta_hat
        th0, th1, th2, th3 = th
        v1 = v01 + a1 * x1
        v2 = v02 - a2 * x1
        x3 = a1 * p1 - a2 * p2
        pl = p1 - p2
        w = 1000.0 * x2
        sf = TWO_OVER_PI * _atan(w)
        dsf = SF_SLOPE0 / (1.0 + w * w)

        z1 = x1 - yd
        e2 = x2 - yd1  # ż1, shared by z2 and ẋ2eq
        z2 = e2 + k1 * z1
        x2eq_dot = yd2 - k1 * e2

        # Network terms: Ŵᵀh, and for the force channel Ŵᵀ∂h/∂x1, Ŵᵀ∂h/∂x2.
        # The indirect estimator replaces Ŵ before Ŵᵀh is used, so it forms
        # Ŵᵀh itself (flow_update) and only h is needed here.
        net = self.net
        force_net = self._force_net
        est = self.estimator
        wh = 0.0
        if net is not None:
            net.evaluate(x1, x2, force_net)
            h = net.h
            wv = self.w_hat
            if force_net:
                dh1, dh2 = net.dh1, net.dh2
                wdh1 = wdh2 = 0.0
                for j in net._index:
                    wj = wv[j]
                    wh += wj * h[j]
                    wdh1 += wj * dh1[j]
                    wdh2 += wj * dh2[j]
            elif est is None:
                for j in net._index:
                    wh += wv[j] * h[j]

        th0x2 = th0 * x2
        th1sf = th1 * sf
        if force_net:
            alpha2 = m * x2eq_dot + th0x2 + th1sf + th2 + wh - k2 * z2
            da_dx1 = wdh1 - k1k2
            da_dx2 = neg_mk1 + th0 + th1 * dsf + wdh2 - k2
            x2dot_hat = (x3 - th0x2 - th1sf - th2 - wh) / m
        else:
            # ARC or the valve-input channel: no network force in α2 (and no ∂(Ŵᵀh)/∂x).
            alpha2 = m * x2eq_dot + th0x2 + th1sf + th2 - k2 * z2
            da_dx1 = -k1k2
            da_dx2 = neg_mk1 + th0 + th1 * dsf - k2
            x2dot_hat = (x3 - th0x2 - th1sf - th2) / m
        z3 = x3 - alpha2
        da_dt = m * (yd3 + k1 * yd2) + k2 * (yd2 + k1 * yd1)

        fc = (a1a1 / v1 + a2a2 / v2) * be * x2
        fu = (a1 / v1 + a2 / v2) * be * pl

        c = da_dx2 / m
        ts = self.ts
        lo0, lo1, lo2, lo3, hi0, hi1, hi2, hi3 = self._theta_bounds
        if est is not None:
            r0, r1, r2 = est.force_rates(x2, x3, sf, th0, th1, th2)
        else:
            # τ1 = φ2·z2 + φ3·z3 (spec eq. 21, 32).
            g0, g1, g2, neg_g3 = self._gamma
            cz = c * z3 - z2
            r0 = g0 * x2 * cz
            r1 = g1 * sf * cz
            r2 = g2 * cz
            # Rate of θ̂4 (unused by the indirect estimator, which sets θ̂4 itself).
            n3 = th3 + ts * (neg_g3 * fu * z3)
            rate3 = ((lo3 if n3 < lo3 else (hi3 if n3 > hi3 else n3)) - th3) / ts
        # The rate used in α̇2c is the one the projection lets through:
        # integrate, clip to the bounds (spec eq. 11), difference back.
        n0 = th0 + ts * r0
        n1 = th1 + ts * r1
        n2 = th2 + ts * r2
        rate0 = ((lo0 if n0 < lo0 else (hi0 if n0 > hi0 else n0)) - th0) / ts
        rate1 = ((lo1 if n1 < lo1 else (hi1 if n1 > hi1 else n1)) - th1) / ts
        rate2 = ((lo2 if n2 < lo2 else (hi2 if n2 > hi2 else n2)) - th2) / ts

        alpha2c_dot = (da_dt + da_dx1 * x2 + da_dx2 * x2dot_hat
                       + x2 * rate0 + sf * rate1 + rate2)
        if force_net:
            # Ŵ̇ = Γ2·((1/m)·∂α2/∂x2·z3 − z2)·h; its term in α̇2c is hᵀŴ̇.
            # The projected new weights are kept for the update below.
            tw = ts * (self.net_gain * (c * z3 - z2))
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

        if est is not None:
            # θ̂4, θ̂5 and Ŵ from data up to the previous command: no circularity with u.
            acting_positive = est.pending[est.head] >= 0.0  # est.acting_command()
            g3 = self._g3(p1, p2, v1, v2, acting_positive)
            th3, self.valve_gain_hat, wh = est.flow_update(
                x3, fc, fu, g3, net.h if net else (), th3, self.valve_gain_hat, self.w_hat)
            th[3] = th3
        numerator = fc + th3 * fu + alpha2c_dot - k3 * z3
        # g3 for the sign of the command about to be sent (the numerator's,
        # since g3 > 0); the estimator's g3 is reused when the signs agree.
        if est is None or (numerator >= 0.0) != acting_positive:
            g3 = self._g3(p1, p2, v1, v2, numerator >= 0.0)
        kv = self.valve_gain_hat
        if self._input_net:
            u_raw = (numerator / g3 - wh) / kv
        else:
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
        if est is not None:
            th[0] = th0 = th0 + ts * rate0
            th[1] = th1 + ts * rate1
            th[2] = th2 = th2 + ts * rate2
            est.pending[est.head] = u  # est.push_command(u)
            est.head = (est.head + 1) % len(est.pending)
        elif not (saturated and self._freeze):
            th[0] = th0 + ts * rate0
            th[1] = th1 + ts * rate1
            th[2] = th2 = th2 + ts * rate2
            th[3] = th3 + ts * rate3
            if force_net:
                wv[:] = self._w_next
            elif net is not None:
                # Ŵ̇ = Γ·g3·z3·h (valve-input channel, docs/controller.md).
                common = self._w_rate * g3 * z3
                wlo, whi = self.w_lo, self.w_hi
                for j in net._index:
                    x = wv[j] + common * h[j]
                    wv[j] = wlo if x < wlo else (whi if x > whi else x)
            if self._kv_adapt:
                x = kv + self._kv_rate * g3 * u * z3
                lo, hi = self._kv_bounds
                self.valve_gain_hat = lo if x < lo else (hi if x > hi else x)
        self.disturbance_estimate = wh + th2 if force_net else wh
        return u

    def signal_values(self) -> tuple[float, ...]:
        th = self.theta_hat
        return (self.z1, self.z2, self.z3, th[0], th[1], th[2], th[3], self.valve_gain_hat,
                self.disturbance_estimate)

    def diagnostics(self) -> dict:
        """A copy of the diagnostic state, for tools and records (allocates)."""
        return {
            "z1": self.z1, "z2": self.z2, "z3": self.z3,
            "theta_hat": list(self.theta_hat), "w_hat": list(self.w_hat),
            "valve_gain_hat": self.valve_gain_hat,
            "disturbance_estimate": self.disturbance_estimate,
            "disturbance_unit": "V" if self.net_channel == "input" else "N",
            "saturated": self.saturated,
        }

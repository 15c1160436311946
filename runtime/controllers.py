"""PID, ARC and ARCNN for the valve-controlled cylinder (spec §4; design in docs/controller.md).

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

from runtime.configschema import fail
from runtime.trajectories import Reference

TWO_OVER_PI = 2.0 / math.pi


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


@dataclass(frozen=True)
class NetworkConfig:
    """The RBF disturbance observer.

    ``channel``: ``force`` (the paper: the network's output is a force added
    to ``α2``), ``input`` (the rig design: a valve-input-equivalent disturbance
    in volts added at the valve, see docs/controller.md) or ``none`` (ARC).
    Node inputs are ``ξᵢ = xᵢ / input_scale[i]`` with ``x = (position,
    velocity)``.  Centres are either listed (``centres``, points in ξ) or
    the tensor grid of ``grid`` (one list of ξ values per input); a grid
    is evaluated separably, which is what keeps a 5×5 network cheap.
    """

    channel: str = field(default="none", metadata={"choices": ("none", "force", "input")})
    input_scale: tuple[float, float] = (1.0, 1.0)
    centres: tuple[tuple[float, float], ...] = ()
    grid: tuple[tuple[float, ...], ...] = ()
    width: float = field(default=5.0, metadata={"range_open": (0.0, 1e6)})
    gain: float = field(default=10.0, metadata={"range": (0.0, 1e12)})
    initial_weight: float = 10.0
    weight_min: float = -100.0
    weight_max: float = 100.0

    def __post_init__(self) -> None:
        if self.channel == "none":
            return
        if bool(self.centres) == bool(self.grid):
            fail("centres", "give exactly one of centres (points) or grid (two axes)")
        if self.grid and len(self.grid) != 2:
            fail("grid", "needs two axes: position values and velocity values")
        if any(s <= 0.0 for s in self.input_scale):
            fail("input_scale", "must be positive")
        if not self.weight_min <= self.initial_weight <= self.weight_max:
            fail("initial_weight", f"outside [weight_min, weight_max] = [{self.weight_min}, {self.weight_max}]")

    @property
    def size(self) -> int:
        if self.channel == "none":
            return 0
        return len(self.centres) if self.centres else len(self.grid[0]) * len(self.grid[1])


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


@dataclass(frozen=True)
class PidConfig:
    """PID on ``e = x1d - x1`` (V/m, V/(m·s), V/(m/s)); the paper's gains by default."""

    kp: float = field(default=200.0, metadata={"range": (0.0, 1e9)})
    ki: float = field(default=0.0, metadata={"range": (0.0, 1e9)})
    kd: float = field(default=50.0, metadata={"range": (0.0, 1e9)})
    integral_limit_v: float = field(default=10.0, metadata={"range": (0.0, 1e6)})
    valve_limit_v: float = field(default=0.0, metadata={"range": (0.0, 1000.0)})


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


# Module-level aliases: one LOAD_GLOBAL instead of a global plus an attribute per call.
_exp = math.exp
_sqrt = math.sqrt
_atan = math.atan
SF_SLOPE0 = TWO_OVER_PI * 1000.0  # Sf'(0); Sf'(v) = SF_SLOPE0 / (1 + (1000 v)²)


class RbfNetwork:
    """Gaussian RBF nodes over ``(position, velocity)`` (spec eq. 18).

    :meth:`evaluate` fills ``h`` and, with ``gradient=True``, ``dh1``/``dh2``
    (∂h/∂x in physical units) in place.  A grid is separable,
    ``h_ab = exp(-k(ξ1 − c1_a)²)·exp(-k(ξ2 − c2_b)²)``: ``n1 + n2`` exponentials
    instead of ``n1·n2``, row-major (``j = a·n2 + b``).
    """

    def __init__(self, cfg: NetworkConfig):
        self.n = cfg.size
        self.s1 = 1.0 / cfg.input_scale[0]
        self.s2 = 1.0 / cfg.input_scale[1]
        self.inv2b2 = 1.0 / (2.0 * cfg.width * cfg.width)
        self.invb2 = 1.0 / (cfg.width * cfg.width)
        self._nk = -self.inv2b2  # exponent factor -1/(2b²), negated once here
        # ∂h_j/∂x_i = -h_j·(ξ_i − c_ji)/b² · ∂ξ_i/∂x_i: the constant factor per input.
        self._g1 = -self.invb2 * self.s1
        self._g2 = -self.invb2 * self.s2
        self.grid = bool(cfg.grid)
        if self.grid:
            self.g1 = tuple(cfg.grid[0])
            self.g2 = tuple(cfg.grid[1])
            self.e1 = [0.0] * len(self.g1)
            self.e2 = [0.0] * len(self.g2)
            self._index1 = range(len(self.g1))
            self._index2 = range(len(self.g2))
            self.c1 = tuple(a for a in self.g1 for _ in self.g2)
            self.c2 = tuple(b for _ in self.g1 for b in self.g2)
        else:
            self.c1 = tuple(c[0] for c in cfg.centres)
            self.c2 = tuple(c[1] for c in cfg.centres)
        self._centres = tuple(zip(self.c1, self.c2))
        self._index = range(self.n)
        self.h = [0.0] * self.n
        self.dh1 = [0.0] * self.n
        self.dh2 = [0.0] * self.n

    def evaluate(self, x1: float, x2: float, gradient: bool) -> None:
        xi1 = x1 * self.s1
        xi2 = x2 * self.s2
        h = self.h
        nk = self._nk
        if self.grid:
            e1, e2, g1, g2 = self.e1, self.e2, self.g1, self.g2
            for i in self._index1:
                d = xi1 - g1[i]
                e1[i] = _exp(nk * d * d)
            for i in self._index2:
                d = xi2 - g2[i]
                e2[i] = _exp(nk * d * d)
            j = 0
            for a in e1:
                for b in e2:
                    h[j] = a * b
                    j += 1
        else:
            j = 0
            for c1, c2 in self._centres:
                d1 = xi1 - c1
                d2 = xi2 - c2
                h[j] = _exp(nk * (d1 * d1 + d2 * d2))
                j += 1
        if gradient:
            dh1, dh2, g1, g2 = self.dh1, self.dh2, self._g1, self._g2
            j = 0
            for c1, c2 in self._centres:
                hj = h[j]
                dh1[j] = g1 * hj * (xi1 - c1)
                dh2[j] = g2 * hj * (xi2 - c2)
                j += 1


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

    def __init__(self, cfg: ArcnnConfig, model: NominalModel, n_weights: int, period_s: float,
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


class PidController:
    """The paper's baseline: ``u = kp·e + ki·∫e + kd·ė`` with ``e = x1d − x1``.

    Gains are read from ``cfg`` once, at construction.
    """

    name = "pid"

    def __init__(self, cfg: PidConfig, reference: Reference, period_s: float):
        self.cfg = cfg
        self.reference = reference
        self.ts = period_s
        self.theta_hat = []
        self.w_hat = []
        self._kp, self._ki, self._kd = cfg.kp, cfg.ki, cfg.kd
        self._integral_limit = cfg.integral_limit_v
        self._valve_limit = cfg.valve_limit_v
        self.reset(0.0, 0.0)

    def reset(self, t0: float, position_m: float) -> None:
        self.reference.origin_s = t0
        self.reference.offset_m = position_m
        self.integral = 0.0
        self.z1 = self.z2 = self.z3 = 0.0
        self.disturbance_estimate = 0.0
        self.valve_gain_hat = 1.0
        self.reference_position = position_m
        self.raw_command = 0.0
        self.saturated = False

    def notice_gap(self, periods: int) -> None:
        """Missed samples: nothing to restart (no filters; the integral is per sample)."""

    def step(self, t: float, x1: float, x2: float, p1: float, p2: float) -> float:
        """Valve command (V). Real-time safe."""
        ref = self.reference
        yd, yd1, _, _ = ref.trajectory.eval(t - ref.origin_s)
        yd += ref.offset_m
        e = yd - x1
        ed = yd1 - x2
        ki = self._ki
        if ki > 0.0:
            lim_i = self._integral_limit
            x = self.integral + ki * e * self.ts
            self.integral = -lim_i if x < -lim_i else (lim_i if x > lim_i else x)
        u_raw = self._kp * e + self.integral + self._kd * ed
        lim = self._valve_limit
        u = (-lim if u_raw < -lim else (lim if u_raw > lim else u_raw)) if lim > 0.0 else u_raw
        self.z1 = -e
        self.raw_command = u_raw
        self.saturated = u != u_raw
        self.reference_position = yd
        return u

    def diagnostics(self) -> dict:
        return {"z1": self.z1, "integral": self.integral, "saturated": self.saturated}

"""The indirect estimator of the rig ARC/ARCNN (docs/controller.md §3).

Pure math, real-time safe: all state preallocated, per-sample methods
allocate nothing but floats.
"""
from __future__ import annotations

import math
from runtime.control.model import NominalModel
from runtime.control.valve import SpoolModel, g3_of

_sqrt = math.sqrt

LEAKAGE_UNIT = 1e-12  # θ4 is estimated in units of 1e-12 m⁵/(N·s) to keep regressors of order one


class RegularisedLeastSquares:
    """Least squares with exponential forgetting towards a prior, in information form.

    Each sample::

        R ← μ R + (1 − μ) R0 + φ φᵀ,     r ← μ r + (1 − μ) R0 θ0 + φ y,     θ̂ = Proj(R⁻¹ r)

    with ``R0 = diag(1/p0)`` and ``θ0`` the prior (the configured initial
    estimate).  It minimises ``Σ μ^(k−i) (y_i − φ_iᵀθ)² + (θ − θ0)ᵀ R0 (θ − θ0)``:
    ordinary forgetting where the data excite a direction, and a slow return
    to the prior where they do not.  That is the point of the design:

    - no covariance wind-up: ``R ≥ R0`` always, so ``R⁻¹ ≤ p0``;
    - no drift when the regressor is poorly excited: an unexcited direction
      keeps its estimate for about ``memory · ln(R_data / R0)`` (minutes with
      the rig's settings) and then relaxes to the prior, never to a bound;
    - no estimate parked on a bound without reason: the projection clips the
      least-squares solution, not an integrator, so nothing winds up against
      a bound and the estimate leaves it as soon as the data do.

    ``excitation`` is the smallest pivot of ``R`` (LDLᵀ) times its prior
    variance: 1 means "the prior only", 1e3 "a thousand times more data than
    prior" in the least excited direction.
    """

    # Never rebound after construction (see runtime.control.fuse); not R and r, which the
    # generic update swaps with its scratch.
    fixed_attributes = frozenset(("n", "mu", "p0", "r0", "theta0", "_prior_r", "_prior_rt", "lo", "hi", "theta"))

    def __init__(self, p0, theta0, lo, hi, forget: float):
        n = len(p0)
        self.n = n
        self.r0 = tuple(1.0 / p for p in p0)
        self.p0 = tuple(p0)
        self.theta0 = tuple(theta0)
        self.lo, self.hi = tuple(lo), tuple(hi)
        self.mu = forget
        self._prior_r = tuple((1.0 - forget) * self.r0[i] for i in range(n))
        self._prior_rt = tuple((1.0 - forget) * self.r0[i] * self.theta0[i] for i in range(n))
        self.R = [0.0] * (n * n)
        self.r = [0.0] * n
        self._R_new = [0.0] * (n * n)  # the generic update's scratch: committed when well posed
        self._r_new = [0.0] * n
        # Samples refused because R + φφᵀ lost a pivot to rounding: a regressor so large
        # (a plant far outside the model, a diverging run) that φφᵀ swamps R in double
        # precision.  Such a sample is dropped whole (R, r and θ̂ stay), so the update
        # never divides by a zero pivot and θ̂ keeps its last well-posed value.
        self.refused_samples = 0
        self.theta = [0.0] * n
        self._L = [0.0] * (n * n)
        self._d = [0.0] * n
        self._z = [0.0] * n
        self._idx = range(n)
        self._pivots = None
        self._excitation = 1.0
        # Unrolled forms for the sizes the rig uses (same arithmetic, ~4x faster in CPython).
        if n == 4:
            self.update = self._update4
        elif n == 2:
            self.update = self._update2
        self.reset()

    def reset(self) -> None:
        n = self.n
        self.R[:] = [0.0] * (n * n)
        for i in self._idx:
            self.R[i * n + i] = self.r0[i]
            self.r[i] = self.r0[i] * self.theta0[i]
            self.theta[i] = self.theta0[i]
        self._pivots = None
        self._excitation = 1.0

    def _update2(self, phi, y: float) -> None:
        self.update2(phi[0], phi[1], y)

    def update2(self, f0: float, f1: float, y: float) -> None:
        """:meth:`update` for two parameters with ``φ = (f0, f1)``, unrolled. Real-time safe."""
        mu, R, r = self.mu, self.R, self.r
        pr0, pr1 = self._prior_r
        prt0, prt1 = self._prior_rt
        r00 = mu * R[0] + f0 * f0 + pr0
        r01 = mu * R[1] + f0 * f1
        r11 = mu * R[3] + f1 * f1 + pr1
        d0 = r00
        l10 = r01 / d0
        d1 = r11 - l10 * l10 * d0
        if not d1 > 0.0:  # see refused_samples
            self.refused_samples += 1
            return
        # Few entries are stored one by one (a slice assignment would pack a tuple first).
        R[0] = r00
        R[1] = r01
        R[2] = r01
        R[3] = r11
        b0 = mu * r[0] + f0 * y + prt0
        b1 = mu * r[1] + f1 * y + prt1
        r[0], r[1] = b0, b1
        self._pivots = (d0, d1)  # excitation, when asked
        z1 = b1 - l10 * b0
        t1 = z1 / d1
        t0 = b0 / d0 - l10 * t1
        lo0, lo1 = self.lo
        hi0, hi1 = self.hi
        th = self.theta
        th[0], th[1] = (lo0 if t0 < lo0 else (hi0 if t0 > hi0 else t0),
                        lo1 if t1 < lo1 else (hi1 if t1 > hi1 else t1))

    def _update4(self, phi, y: float) -> None:
        self.update4(phi[0], phi[1], phi[2], phi[3], y)

    def update4(self, f0: float, f1: float, f2: float, f3: float, y: float) -> None:
        """:meth:`update` for four parameters with ``φ = (f0, …, f3)``, unrolled. Real-time safe."""
        mu, R, r = self.mu, self.R, self.r
        pr0, pr1, pr2, pr3 = self._prior_r
        # Upper triangle of R (row-major 4×4), updated and mirrored.
        r00 = mu * R[0] + f0 * f0 + pr0
        r01 = mu * R[1] + f0 * f1
        r02 = mu * R[2] + f0 * f2
        r03 = mu * R[3] + f0 * f3
        r11 = mu * R[5] + f1 * f1 + pr1
        r12 = mu * R[6] + f1 * f2
        r13 = mu * R[7] + f1 * f3
        r22 = mu * R[10] + f2 * f2 + pr2
        r23 = mu * R[11] + f2 * f3
        r33 = mu * R[15] + f3 * f3 + pr3
        # LDLᵀ, each pivot checked before it divides (see refused_samples).
        d0 = r00
        l10, l20, l30 = r01 / d0, r02 / d0, r03 / d0
        d1 = r11 - l10 * l10 * d0
        if not d1 > 0.0:
            self.refused_samples += 1
            return
        l21 = (r12 - l20 * l10 * d0) / d1
        l31 = (r13 - l30 * l10 * d0) / d1
        d2 = r22 - l20 * l20 * d0 - l21 * l21 * d1
        if not d2 > 0.0:
            self.refused_samples += 1
            return
        l32 = (r23 - l30 * l20 * d0 - l31 * l21 * d1) / d2
        d3 = r33 - l30 * l30 * d0 - l31 * l31 * d1 - l32 * l32 * d2
        if not d3 > 0.0:
            self.refused_samples += 1
            return
        R[:] = (r00, r01, r02, r03, r01, r11, r12, r13, r02, r12, r22, r23, r03, r13, r23, r33)
        prt0, prt1, prt2, prt3 = self._prior_rt
        b0 = mu * r[0] + f0 * y + prt0
        b1 = mu * r[1] + f1 * y + prt1
        b2 = mu * r[2] + f2 * y + prt2
        b3 = mu * r[3] + f3 * y + prt3
        r[0] = b0  # one by one (a slice assignment of a few entries would pack a tuple first)
        r[1] = b1
        r[2] = b2
        r[3] = b3
        self._pivots = (d0, d1, d2, d3)  # excitation, when asked
        z1 = b1 - l10 * b0
        z2 = b2 - l20 * b0 - l21 * z1
        z3 = b3 - l30 * b0 - l31 * z1 - l32 * z2
        t3 = z3 / d3
        t2 = z2 / d2 - l32 * t3
        t1 = z1 / d1 - l21 * t2 - l31 * t3
        t0 = b0 / d0 - l10 * t1 - l20 * t2 - l30 * t3
        lo0, lo1, lo2, lo3 = self.lo
        hi0, hi1, hi2, hi3 = self.hi
        th = self.theta
        th[0] = lo0 if t0 < lo0 else (hi0 if t0 > hi0 else t0)
        th[1] = lo1 if t1 < lo1 else (hi1 if t1 > hi1 else t1)
        th[2] = lo2 if t2 < lo2 else (hi2 if t2 > hi2 else t2)
        th[3] = lo3 if t3 < lo3 else (hi3 if t3 > hi3 else t3)

    @property
    def excitation(self) -> float:
        """The smallest pivot of the last update times its prior variance (1.0 before any update).

        Computed when asked (diagnostics), from the pivots the update keeps:
        the minimum of the same products the update would have formed."""
        d = self._pivots
        if d is None:
            return self._excitation
        p0 = self.p0
        ex = d[0] * p0[0]
        for i in range(1, len(d)):
            e = d[i] * p0[i]
            if e < ex:
                ex = e
        return ex

    def update(self, phi, y: float) -> None:
        """One sample ``y ≈ φᵀθ``; ``theta`` holds the new projected estimate. Real-time safe."""
        n, mu, idx = self.n, self.mu, self._idx
        R, r = self._R_new, self._r_new
        R[:] = self.R
        r[:] = self.r
        pr, prt = self._prior_r, self._prior_rt
        for i in idx:
            pi = phi[i]
            row = i * n
            for j in range(i, n):
                R[row + j] = mu * R[row + j] + pi * phi[j]
            R[row + i] += pr[i]
            r[i] = mu * r[i] + pi * y + prt[i]
        # LDLᵀ of the upper triangle (R symmetric, positive definite: R ≥ (1 − μᵏ)R0 + μᵏR(0)).
        L, d, z = self._L, self._d, self._z
        ex = math.inf
        for j in idx:
            s = R[j * n + j]
            for k in range(j):
                ljk = L[j * n + k]
                s -= ljk * ljk * d[k]
            if not s > 0.0:  # see refused_samples: R and r stay as they were
                self.refused_samples += 1
                return
            d[j] = s
            e = s * self.p0[j]
            if e < ex:
                ex = e
            inv = 1.0 / s
            for i in range(j + 1, n):
                s2 = R[j * n + i]
                for k in range(j):
                    s2 -= L[i * n + k] * L[j * n + k] * d[k]
                L[i * n + j] = s2 * inv
        self.R, self._R_new = R, self.R
        self.r, self._r_new = r, self.r
        self._pivots = None
        self._excitation = ex
        for i in idx:  # L z = r
            s = r[i]
            for k in range(i):
                s -= L[i * n + k] * z[k]
            z[i] = s
        th, lo, hi = self.theta, self.lo, self.hi
        for i in range(n - 1, -1, -1):  # D Lᵀ θ = z
            s = z[i] / d[i]
            for k in range(i + 1, n):
                s -= L[k * n + i] * th[k]
            th[i] = s
        for i in idx:
            x = th[i]
            th[i] = lo[i] if x < lo[i] else (hi[i] if x > hi[i] else x)


class IndirectEstimator:
    """Estimates from filtered prediction errors of the force and the pressure equation.

    Force equation (eq. 1), with the mass among the unknowns::

        x3 = m ẋ2 + θ1 x2 + θ2 Sf(x2) + θ3

    Pressure equation (eq. 7–9) with a valve-gain factor θ5, the spool
    opening ``xs`` (the command through the told spool model) and a
    valve-input disturbance ``Δ(x) ≈ Ŵᵀh(x)``::

        ẋ3 + fc = g3 (θ5 xs + Δ) − θ4 fu

    Both pass through one first-order filter so nothing measured is
    differentiated (the exact discrete form of docs/controller.md §3); the
    parameters come from :class:`RegularisedLeastSquares`, the network from a
    normalised gradient on what the ARC part (θ5, θ4) leaves unexplained.
    Nothing here depends on z2 or z3: the delayed loop cannot feed its own
    error back through the estimates.

    Timing: a sample arrives ``latency`` periods after it was taken, a
    command starts acting ``delay`` periods after it was sent; the command
    acting between the previous sample and this one was therefore sent
    ``latency + delay + 1`` cycles ago (``history.sent``).
    """

    # Never rebound after construction (see runtime.control.fuse; an unpickled estimator
    # makes its kernels before its controller fuses its step).
    fixed_attributes = frozenset((
        "ts", "a", "cd", "m_nominal", "ps", "pr", "a1", "a2", "g", "be", "g_be", "g3n", "_inv_g3n",
        "estimate_mass", "force", "flow", "_phi_force", "history", "lag", "spool", "n", "g3hf", "prev_g3h",
        "w_rate", "w_keep", "nu", "dead_zone", "_w_bounds", "_net", "_network_first", "_network_update"))

    def __init__(self, cfg: "ArcnnConfig", model: NominalModel, net, period_s: float,
                 history, lag_cycles: int):
        """``net``: the :class:`runtime.control.network.RbfNetwork` whose weights the network part fits,
        or None (ARC)."""
        ind = cfg.indirect
        lam = ind.filter_rad_s
        self.a = 1.0 - math.exp(-lam * period_s)
        self.cd = self.a / ((1.0 - self.a) * period_s)
        self.ts = period_s
        self.m_nominal = model.mass_kg
        self.ps, self.pr = model.supply_pressure_pa, model.return_pressure_pa
        self.a1, self.a2 = model.area1_m2, model.area2_m2
        self.g, self.be = model.flow_gain, model.bulk_modulus_pa
        self.g_be = self.g * self.be
        half = 0.5 * (model.supply_pressure_pa - model.return_pressure_pa)
        root = math.sqrt(half)
        # g3 at the balanced state: scales the pressure equation to volts.
        g3n = (model.area1_m2 * root / model.chamber1_dead_volume_m3
               + model.area2_m2 * root / model.chamber2_dead_volume_m3) * self.g_be
        # Floored as g3_of floors g3 (runtime/control/valve.py): a told g·βe that
        # underflows to 0 (βe = 5e-324 Pa is in range) must not divide by zero.
        self.g3n = g3n if g3n > 1e-9 else 1e-9
        self._inv_g3n = 1.0 / self.g3n
        forget = 1.0 - period_s / ind.memory_s
        self.estimate_mass = ind.estimate_mass
        th0 = cfg.theta_init
        if self.estimate_mass:
            lo_m, hi_m = (r * model.mass_kg for r in ind.mass_range)
            self.force = RegularisedLeastSquares(
                (ind.mass_p0,) + tuple(ind.force_p0), (model.mass_kg,) + tuple(th0[:3]),
                (lo_m,) + tuple(cfg.theta_min[:3]), (hi_m,) + tuple(cfg.theta_max[:3]), forget)
        else:
            self.force = RegularisedLeastSquares(ind.force_p0, th0[:3], cfg.theta_min[:3], cfg.theta_max[:3],
                                                 forget)
        self._phi_force = [0.0] * self.force.n
        kv0 = cfg.valve_gain_init
        kv_lo, kv_hi = (cfg.valve_gain_min, cfg.valve_gain_max) if cfg.valve_gain_estimate else (kv0, kv0)
        self.flow = RegularisedLeastSquares(
            (ind.valve_gain_p0 if cfg.valve_gain_estimate else 1e-12, ind.leakage_p0),
            (kv0, th0[3] / LEAKAGE_UNIT), (kv_lo, cfg.theta_min[3] / LEAKAGE_UNIT),
            (kv_hi, cfg.theta_max[3] / LEAKAGE_UNIT), forget)
        self.history = history
        self.lag = lag_cycles  # latency + delay + 1: the acting command was sent this many cycles ago
        self.spool = SpoolModel(model.spool_order, model.spool_bandwidth_hz, model.spool_damping, period_s)
        n_weights = net.n if net is not None else 0
        self.n = n_weights
        self._index = range(n_weights)
        self.g3hf = [0.0] * n_weights
        self.prev_g3h = [0.0] * n_weights
        self.w_rate = ind.network_gain * period_s
        self.w_keep = 1.0 - ind.network_leakage * period_s
        self.nu = ind.network_normalisation
        self.dead_zone = ind.network_dead_zone_v
        self._w_bounds = (cfg.network.weight_min, cfg.network.weight_max)
        self._net = net
        if n_weights:
            self._network_first, self._network_update = self._make_network_kernels(net)
        self.reset()

    # Generated functions neither pickle nor belong to a copy (they are bound to
    # this estimator's lists): a copy or an unpickled estimator makes its own.
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_network_first", None)
        state.pop("_network_update", None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if self.n:
            self._network_first, self._network_update = self._make_network_kernels(self._net)

    # -- state -------------------------------------------------------------
    def reset(self) -> None:
        self.force.reset()
        self.flow.reset()
        self.spool.reset()
        self.restart()
        self.force_error = 0.0
        self.flow_error = 0.0
        self.network_error = 0.0

    def restart(self) -> None:
        """Restart the filters from the next sample; estimates and information are kept.

        For missed samples: the filtered regressions assume one period between
        samples, and zero filter states with the derivative filters started
        at the next sample keep both sides of each filtered equation consistent.
        """
        self.started = False
        self.x2d = self.x2f = self.x3f = self.sff = self.onef = 0.0
        self.prev_x2 = self.prev_x3 = self.prev_sf = 0.0
        self.x3d = self.fcf = self.g3xf = self.fuf = 0.0
        self.prev_fc = self.prev_fu = self.prev_g3x = 0.0
        self.g3hf[:] = [0.0] * self.n
        self.prev_g3h[:] = [0.0] * self.n

    # -- estimates ---------------------------------------------------------
    def force_estimates(self) -> tuple[float, float, float, float]:
        """``(m̂, θ̂1, θ̂2, θ̂3)``."""
        th = self.force.theta
        if self.estimate_mass:
            return th[0], th[1], th[2], th[3]
        return self.m_nominal, th[0], th[1], th[2]

    def flow_estimates(self) -> tuple[float, float]:
        """``(θ̂5, θ̂4)``."""
        th = self.flow.theta
        return th[0], th[1] * LEAKAGE_UNIT

    # -- per sample --------------------------------------------------------
    def update(self, x1: float, x2: float, x3: float, sf: float, fc: float, fu: float, p1: float, p2: float,
               v1: float, v2: float, w) -> float:
        """Take one sample; returns ``Ŵᵀh(x1, x2)`` with the updated weights (0.0 without network).
        Real-time safe.

        ``w`` (the network weights) is updated in place from the part of the
        pressure equation the ARC estimates leave unexplained; the network
        is evaluated at ``(x1, x2)`` inside the generated kernels (its ``h``
        list is not filled: nothing in this design reads it).  The spool
        twin's ``position`` is the opening ``xs`` at the sample's instant.

        The least squares take φ as arguments (``update4``/``update2``), and
        the rig controller runs this written out in its fused step
        (runtime.control.fuse): at 1 kHz in CPython a call and its
        tuples cost as much as the arithmetic they carry.
        """
        # The acting command through the spool twin.
        u_acting = self.history.sent(self.lag)
        xs = self.spool.advance(u_acting)
        g3 = g3_of(p1, p2, v1, v2, xs >= 0.0, self.ps, self.pr, self.a1, self.a2, self.g, self.be)
        g3x = g3 * xs
        if not self.started:
            self.started = True
            self.x2d = x2
            self.x3d = x3
            self.prev_x2, self.prev_x3, self.prev_sf = x2, x3, sf
            self.prev_fc, self.prev_fu, self.prev_g3x = fc, fu, g3x
            return self._network_first(x1, x2, g3, w) if self.n else 0.0
        a = self.a
        # Force equation: x3 = m ẋ2 + θ1 x2 + θ2 Sf + θ3, filtered.
        x2d, x2f, x3f, sff, onef = self.x2d, self.x2f, self.x3f, self.sff, self.onef  # each read once
        x2d = x2d + a * (x2 - x2d)
        x2f = x2f + a * (0.5 * (x2 + self.prev_x2) - x2f)
        x3f = x3f + a * (0.5 * (x3 + self.prev_x3) - x3f)
        sff = sff + a * (0.5 * (sf + self.prev_sf) - sff)
        onef = onef + a * (1.0 - onef)
        self.x2d, self.x2f, self.x3f, self.sff, self.onef = x2d, x2f, x3f, sff, onef
        self.prev_x2, self.prev_x3, self.prev_sf = x2, x3, sf
        acc = self.cd * (x2 - x2d)  # F[ẋ2], exactly
        force = self.force
        th = force.theta
        # The prediction φᵀθ̂ is summed from 0.0 in the order of φ, as a loop would.
        if self.estimate_mass:
            y = x3f
            self.force_error = y - (0.0 + acc * th[0] + x2f * th[1] + sff * th[2] + onef * th[3])
            force.update4(acc, x2f, sff, onef, y)
        else:
            phi = self._phi_force
            phi[0], phi[1], phi[2] = x2f, sff, onef
            y = x3f - self.m_nominal * acc
            self.force_error = y - (0.0 + x2f * th[0] + sff * th[1] + onef * th[2])
            force.update(phi, y)

        # Pressure equation, in volts: (ẋ3 + fc)/g3n = θ5 F[g3 xs]/g3n − θ4 F[fu]/g3n + Wᵀ F[g3 h]/g3n.
        inv = self._inv_g3n
        x3d, fcf, fuf, g3xf = self.x3d, self.fcf, self.fuf, self.g3xf
        x3d = x3d + a * (x3 - x3d)
        fcf = fcf + a * (0.5 * (fc + self.prev_fc) - fcf)
        fuf = fuf + a * (0.5 * (fu + self.prev_fu) - fuf)
        g3xf = g3xf + a * (0.5 * (g3x + self.prev_g3x) - g3xf)
        self.x3d, self.fcf, self.fuf, self.g3xf = x3d, fcf, fuf, g3xf
        self.prev_fc, self.prev_fu, self.prev_g3x = fc, fu, g3x
        y = (self.cd * (x3 - x3d) + fcf) * inv
        f0 = g3xf * inv
        f1 = -fuf * LEAKAGE_UNIT * inv
        flow = self.flow
        kv, th4s = flow.theta
        eps0 = y - f0 * kv - f1 * th4s
        self.flow_error = eps0
        flow.update2(f0, f1, y)
        if not self.n:
            return 0.0
        # The network fits what the ARC part leaves: it cannot take over the
        # valve gain (θ̂5 is estimated as if there were no network, so a gain
        # error stays in θ̂5), and it learns nothing where ARC explains all.
        return self._network_update(x1, x2, g3, eps0, w)

    # -- the network part: loops (the definition) and the generated kernels that run -------
    def _network_first_generic(self, h, g3: float) -> None:
        """The first sample's network part as a loop over the nodes: the filters' previous inputs."""
        g3_half = 0.5 * g3
        prev_g3h = self.prev_g3h
        for j in self._index:
            prev_g3h[j] = g3_half * h[j]

    def _network_update_generic(self, h, g3: float, eps0: float, w) -> None:
        """The network part of :meth:`update` as loops over the nodes, for activations ``h``: what the
        generated kernels unroll (tests/test_control_kernels.py compares the two bit for bit)."""
        a, inv, index = self.a, self._inv_g3n, self._index
        g3hf, prev_g3h = self.g3hf, self.prev_g3h
        g3_half = 0.5 * g3
        pred = 0.0
        sq = 0.0
        for j in index:
            gh = g3_half * h[j]
            f = g3hf[j] + a * ((gh + prev_g3h[j]) - g3hf[j])
            g3hf[j] = f
            prev_g3h[j] = gh
            pj = f * inv
            pred += pj * w[j]
            sq += pj * pj
        eps = eps0 - pred
        self.network_error = eps
        dz = self.dead_zone
        if eps > dz:
            eps -= dz
        elif eps < -dz:
            eps += dz
        else:
            eps = 0.0
        kw = self.w_rate * eps / (1.0 + self.nu * sq) * inv
        keep = self.w_keep
        wlo, whi = self._w_bounds
        for j in index:
            x = keep * w[j] + kw * g3hf[j]
            w[j] = wlo if x < wlo else (whi if x > whi else x)

    def _make_network_kernels(self, net):
        """Generate ``first(x1, x2, g3, w)`` and ``update(x1, x2, g3, eps0, w)``: the network's
        evaluation, the first sample's (or the update's) filter and weight step of
        :meth:`_network_update_generic`, and ``Σ w[j]·h[j]`` with the new weights, unrolled over
        the nodes with the constants as literals.  Both return that sum."""
        n = net.n
        lit = net._literal
        J = range(n)

        def seq(fmt: str) -> str:
            return ", ".join(fmt.format(j=j) for j in J) + ","

        def total(fmt: str) -> str:  # summed from 0.0 in node order, as the loops do
            return "0.0" + "".join(" + " + fmt.format(j=j) for j in J)

        a, inv = lit(self.a), lit(self._inv_g3n)
        wlo, whi = (lit(b) for b in self._w_bounds)
        dz = lit(self.dead_zone)
        evaluation = net.source_lines("x1", "x2")
        # The activations stay locals: nothing in the rig design reads the network's ``h``.
        first = ["def first(x1, x2, g3, w):", *evaluation,
                 "    g3_half = 0.5 * g3",
                 f"    PREV[:] = ({seq('g3_half * h{j}')})",
                 f"    {seq('w{j}')} = w",
                 f"    return {total('w{j} * h{j}')}"]
        update = ["def update(x1, x2, g3, eps0, w):", *evaluation,
                  "    g3_half = 0.5 * g3",
                  *(f"    gh{j} = g3_half * h{j}" for j in J),
                  f"    {seq('f{j}')} = G3HF",
                  f"    {seq('q{j}')} = PREV",
                  *(f"    f{j} = f{j} + {a} * ((gh{j} + q{j}) - f{j})" for j in J),
                  f"    G3HF[:] = ({seq('f{j}')})",
                  f"    PREV[:] = ({seq('gh{j}')})",
                  *(f"    p{j} = f{j} * {inv}" for j in J),
                  f"    {seq('w{j}')} = w",
                  f"    eps = eps0 - ({total('p{j} * w{j}')})",
                  f"    sq = {total('p{j} * p{j}')}",
                  "    EST.network_error = eps",
                  f"    if eps > {dz}:",
                  f"        eps -= {dz}",
                  f"    elif eps < -{dz}:",
                  f"        eps += {dz}",
                  "    else:",
                  "        eps = 0.0",
                  f"    kw = {lit(self.w_rate)} * eps / (1.0 + {lit(self.nu)} * sq) * {inv}",
                  *(f"    x = {lit(self.w_keep)} * w{j} + kw * f{j}\n"
                    f"    w{j} = {wlo} if x < {wlo} else ({whi} if x > {whi} else x)" for j in J),
                  f"    w[:] = ({seq('w{j}')})",
                  f"    return {total('w{j} * h{j}')}"]
        ns = net.namespace()
        ns.update(G3HF=self.g3hf, PREV=self.prev_g3h, EST=self)
        exec(compile("\n".join(first + update) + "\n", f"<rig network kernels, {n} nodes>", "exec"), ns)
        return ns["first"], ns["update"]

"""Valve-controlled double-acting cylinder with an inertia load (spec §1).

Pure math: no I/O, no clock, no logging.  :class:`HydraulicAxis` holds the
state ``y, ẏ, P1, P2`` (plus the spool state when spool dynamics are on) and
advances it by one sample with fixed-step RK4 split into internal substeps.

The valve receives ``u_valve = disturbance_case(u, y, ẏ)`` (spec §3: the
disturbance is applied on the plant side, after the command crossed the bus),
then the valve input saturates (when configured), then the spool follows with
optional first- or second-order dynamics (normalised so the spool state is in
volts: ``xv = ki * spool_v``).

Modelling choices the spec leaves open:

- Pressures are clamped to ``[Pr, Ps]`` after every substep and the square-root
  arguments of eq. 6 are clamped at zero (Assumption 1).
- End-stops are inelastic: at a stop the position is clamped and the velocity
  component into the stop removed.  A rig's cushions are stiffer than anything
  a controller sees at 1 kHz; the point is that the emulator never runs past
  its stroke.
- ``d(y, ẏ, t)`` is a user load force (N) opposing motion like eq. 1's ``d``;
  the default adds nothing.
"""
from __future__ import annotations

import math
import re
from typing import Callable

from plant_emulator.config import PlantParams

TWO_OVER_PI = 2.0 / math.pi


def friction_shape(v: float) -> float:
    """Smooth Coulomb shape ``Sf(v) = (2/π) atan(1000 v)`` (spec §1)."""
    return TWO_OVER_PI * math.atan(1000.0 * v)


# Disturbance cases (spec §3): what the valve actually receives.
def case_normal(u: float, y: float, v: float) -> float:
    return u


def case_input(u: float, y: float, v: float) -> float:
    return 0.5 * u


def case_position_velocity(u: float, y: float, v: float) -> float:
    return u - 0.5 * y * v


def case_position_velocity_input(u: float, y: float, v: float) -> float:
    return 0.5 * u - 0.5 * y * v


DISTURBANCE_CASES: dict[int, Callable[[float, float, float], float]] = {
    1: case_normal,
    2: case_input,
    3: case_position_velocity,
    4: case_position_velocity_input,
}

# The same cases as expressions of ``u, y, v``, operation for operation (the
# generated RK4 inlines them; tests/test_fingerprint.py checks every case
# against the functions above bit for bit).
CASE_EXPRESSIONS: dict[int, str] = {
    1: "u",
    2: "0.5 * u",
    3: "u - 0.5 * y * v",
    4: "0.5 * u - 0.5 * y * v",
}

CASE_NAMES = {1: "normal", 2: "input", 3: "position-velocity", 4: "position-velocity-input"}

LoadForce = Callable[[float, float, float], float]


def no_load(y: float, v: float, t: float) -> float:
    return 0.0


class HydraulicAxis:
    """The cylinder, valve and load; call :meth:`step` once per sample.

    ``step(u, dt)`` applies the valve command ``u`` (V, as sent by the
    controller) as a zero-order hold over ``dt`` seconds.
    """

    __slots__ = (
        "p", "case", "load_force", "t", "y", "v", "p1", "p2", "spool", "spool_rate",
        "last_valve_input", "_ps", "_pr", "_a1", "_a2", "_v01", "_v02", "_m", "_b", "_af",
        "_dn", "_ct", "_g", "_be", "_ymin", "_ymax", "_ulim", "_order", "_wn", "_zeta",
        "_substeps", "_case_number", "_fast_step",
    )

    def __init__(self, params: PlantParams, case: int = 1, load_force: LoadForce | None = None):
        if case not in DISTURBANCE_CASES:
            raise ValueError(f"case must be one of {sorted(DISTURBANCE_CASES)}, got {case}")
        self.p = params
        self.case = DISTURBANCE_CASES[case]
        self._case_number = case
        self.load_force = load_force or no_load
        self._ps = params.supply_pressure_pa
        self._pr = params.return_pressure_pa
        self._a1 = params.area1_m2
        self._a2 = params.area2_m2
        self._v01 = params.chamber1_dead_volume_m3
        self._v02 = params.chamber2_dead_volume_m3
        self._m = params.mass_kg
        self._b = params.viscous_damping_n_s_m
        self._af = params.coulomb_friction_n
        self._dn = params.nominal_disturbance_n
        self._ct = params.leakage_m5_n_s
        self._g = params.flow_gain
        self._be = params.bulk_modulus_pa
        self._ymin = params.stroke_min_m
        self._ymax = params.stroke_max_m
        self._ulim = params.valve_input_limit_v
        self._order = {"none": 0, "first": 1, "second": 2}[params.spool_order]
        self._wn = 2.0 * math.pi * params.spool_bandwidth_hz
        self._zeta = params.spool_damping
        self._substeps = params.substeps
        # The generated RK4 covers the rig's plant (no spool dynamics, no user
        # load force); anything else takes the generic loop below.
        self._fast_step = (_generated_step(case, self._ulim > 0.0)
                           if self._order == 0 and self.load_force is no_load else None)
        self.reset()

    def reset(self) -> None:
        p = self.p
        self.t = 0.0
        self.y = p.initial_position_m
        self.v = p.initial_velocity_m_s
        self.p1 = p.p1_initial
        self.p2 = p.p2_initial
        self.spool = 0.0
        self.spool_rate = 0.0
        self.last_valve_input = 0.0

    @property
    def load_pressure(self) -> float:
        return self.p1 - self.p2

    @property
    def load_force_n(self) -> float:
        """``x3 = A1 P1 - A2 P2`` (N)."""
        return self._a1 * self.p1 - self._a2 * self.p2

    def _deriv(self, y, v, p1, p2, s, r, u, t):
        """Time derivatives of (y, v, P1, P2, spool, spool rate) under command ``u``."""
        uv = self.valve_input_at(u, y, v)
        order = self._order
        if order == 0:
            xs, ds, dr = uv, 0.0, 0.0
        elif order == 1:
            xs, ds, dr = s, self._wn * (uv - s), 0.0
        else:
            wn = self._wn
            xs, ds, dr = s, r, wn * wn * (uv - s) - 2.0 * self._zeta * wn * r
        ps, pr = self._ps, self._pr
        if xs >= 0.0:
            r1 = math.sqrt(ps - p1) if p1 < ps else 0.0
            r2 = math.sqrt(p2 - pr) if p2 > pr else 0.0
        else:
            r1 = math.sqrt(p1 - pr) if p1 > pr else 0.0
            r2 = math.sqrt(ps - p2) if p2 < ps else 0.0
        gx = self._g * xs
        pl = p1 - p2
        a1, a2 = self._a1, self._a2
        acc = (a1 * p1 - a2 * p2 - self._b * v - self._af * TWO_OVER_PI * math.atan(1000.0 * v)
               - self._dn - self.load_force(y, v, t)) / self._m
        ct_pl = self._ct * pl
        dp1 = self._be / (self._v01 + a1 * y) * (-a1 * v - ct_pl + gx * r1)
        dp2 = self._be / (self._v02 - a2 * y) * (a2 * v + ct_pl - gx * r2)
        return v, acc, dp1, dp2, ds, dr

    def valve_input_at(self, u: float, y: float, v: float) -> float:
        uv = self.case(u, y, v)
        lim = self._ulim
        if lim > 0.0:
            if uv > lim:
                return lim
            if uv < -lim:
                return -lim
        return uv

    def step(self, u: float, dt: float) -> None:
        """Advance by ``dt`` with valve command ``u`` held constant (ZOH), RK4 in substeps."""
        fast = self._fast_step
        if fast is not None:
            fast(self, u, dt)
            return
        self.step_generic(u, dt)

    def step_generic(self, u: float, dt: float) -> None:
        """:meth:`step` through :meth:`_deriv`: every configuration (the reference of the generated one)."""
        n = self._substeps
        h = dt / n
        hh = 0.5 * h
        sixth = h / 6.0
        d = self._deriv
        ps, pr, ymin, ymax = self._ps, self._pr, self._ymin, self._ymax
        y, v, p1, p2, s, r, t = self.y, self.v, self.p1, self.p2, self.spool, self.spool_rate, self.t
        for _ in range(n):
            k1 = d(y, v, p1, p2, s, r, u, t)
            k2 = d(y + hh * k1[0], v + hh * k1[1], p1 + hh * k1[2], p2 + hh * k1[3],
                   s + hh * k1[4], r + hh * k1[5], u, t + hh)
            k3 = d(y + hh * k2[0], v + hh * k2[1], p1 + hh * k2[2], p2 + hh * k2[3],
                   s + hh * k2[4], r + hh * k2[5], u, t + hh)
            k4 = d(y + h * k3[0], v + h * k3[1], p1 + h * k3[2], p2 + h * k3[3],
                   s + h * k3[4], r + h * k3[5], u, t + h)
            y += sixth * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            v += sixth * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            p1 += sixth * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            p2 += sixth * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
            s += sixth * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
            r += sixth * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
            t += h
            p1 = ps if p1 > ps else (pr if p1 < pr else p1)
            p2 = ps if p2 > ps else (pr if p2 < pr else p2)
            if y > ymax:
                y = ymax
                if v > 0.0:
                    v = 0.0
            elif y < ymin:
                y = ymin
                if v < 0.0:
                    v = 0.0
        self.y, self.v, self.p1, self.p2, self.spool, self.spool_rate, self.t = y, v, p1, p2, s, r, t
        self.last_valve_input = self.valve_input_at(u, y, v)


# --------------------------------------------------------------------------------------
# Generated RK4: the generic step with _deriv and the case inlined, for spool order
# "none" without a user load force.  The same floating-point operations in the
# same order as HydraulicAxis.step_generic (so the same bits); what goes is the
# per-stage calls (_deriv, valve_input_at, the case, load_force) and their tuples.
# Operations that are dropped are exact no-ops: ``x - 0.0`` (the zero load force),
# the spool state (its derivatives are 0.0: ``s + sixth * 0.0`` is ``s``).
# Factors the generic code recomputes are hoisted as the same products:
# ``af * TWO_OVER_PI * atan(...)`` is ``(af * TWO_OVER_PI) * atan(...)``, ``-a1 * v``
# is ``(-a1) * v``.

_GENERATED: dict[tuple[int, bool], Callable] = {}


def _valve_input_source(case: int, limited: bool, y: str, v: str, out: str, indent: str) -> list[str]:
    expr = re.sub(r"\bv\b", v, re.sub(r"\by\b", y, CASE_EXPRESSIONS[case]))
    lines = [f"{out} = {expr}"]
    if limited:
        lines += [f"if {out} > lim:", f"    {out} = lim", f"elif {out} < nlim:", f"    {out} = nlim"]
    return [indent + line for line in lines]


def _deriv_source(case: int, limited: bool, y: str, v: str, p1: str, p2: str, k: str, indent: str) -> list[str]:
    """Lines computing acc{k}, dp1{k}, dp2{k} (the y derivative is ``v`` itself)."""
    lines = _valve_input_source(case, limited, y, v, "uv", indent)
    lines += [indent + line for line in (
        "if uv >= 0.0:",
        f"    r1 = sqrt(ps - {p1}) if {p1} < ps else 0.0",
        f"    r2 = sqrt({p2} - pr) if {p2} > pr else 0.0",
        "else:",
        f"    r1 = sqrt({p1} - pr) if {p1} > pr else 0.0",
        f"    r2 = sqrt(ps - {p2}) if {p2} < ps else 0.0",
        "gx = g * uv",
        f"ct_pl = ct * ({p1} - {p2})",
        f"acc{k} = (a1 * {p1} - a2 * {p2} - b * {v} - afc * atan(1000.0 * {v}) - dn) / m",
        f"dp1{k} = be / (v01 + a1 * {y}) * (na1 * {v} - ct_pl + gx * r1)",
        f"dp2{k} = be / (v02 - a2 * {y}) * (a2 * {v} + ct_pl - gx * r2)",
    )]
    return lines


def _step_source(case: int, limited: bool) -> str:
    i2 = " " * 8
    src = [
        "def step(self, u, dt):",
        "    n = self._substeps",
        "    h = dt / n",
        "    hh = 0.5 * h",
        "    sixth = h / 6.0",
        "    ps, pr, ymin, ymax = self._ps, self._pr, self._ymin, self._ymax",
        "    a1, a2, na1, b, afc, dn, m = self._a1, self._a2, -self._a1, self._b, self._af * TWO_OVER_PI, "
        "self._dn, self._m",
        "    ct, g, be, v01, v02 = self._ct, self._g, self._be, self._v01, self._v02",
        "    lim = self._ulim",
        "    nlim = -lim",
        "    y, v, p1, p2, t = self.y, self.v, self.p1, self.p2, self.t",
        "    for _ in range(n):",
    ]
    src += _deriv_source(case, limited, "y", "v", "p1", "p2", "1", i2)
    src += [i2 + "y2 = y + hh * v", i2 + "v2 = v + hh * acc1", i2 + "p12 = p1 + hh * dp11",
            i2 + "p22 = p2 + hh * dp21"]
    src += _deriv_source(case, limited, "y2", "v2", "p12", "p22", "2", i2)
    src += [i2 + "y3 = y + hh * v2", i2 + "v3 = v + hh * acc2", i2 + "p13 = p1 + hh * dp12",
            i2 + "p23 = p2 + hh * dp22"]
    src += _deriv_source(case, limited, "y3", "v3", "p13", "p23", "3", i2)
    src += [i2 + "y4 = y + h * v3", i2 + "v4 = v + h * acc3", i2 + "p14 = p1 + h * dp13",
            i2 + "p24 = p2 + h * dp23"]
    src += _deriv_source(case, limited, "y4", "v4", "p14", "p24", "4", i2)
    src += [i2 + line for line in (
        "y += sixth * (v + 2.0 * v2 + 2.0 * v3 + v4)",
        "v += sixth * (acc1 + 2.0 * acc2 + 2.0 * acc3 + acc4)",
        "p1 += sixth * (dp11 + 2.0 * dp12 + 2.0 * dp13 + dp14)",
        "p2 += sixth * (dp21 + 2.0 * dp22 + 2.0 * dp23 + dp24)",
        "t += h",
        "p1 = ps if p1 > ps else (pr if p1 < pr else p1)",
        "p2 = ps if p2 > ps else (pr if p2 < pr else p2)",
        "if y > ymax:",
        "    y = ymax",
        "    if v > 0.0:",
        "        v = 0.0",
        "elif y < ymin:",
        "    y = ymin",
        "    if v < 0.0:",
        "        v = 0.0",
    )]
    src += ["    self.y, self.v, self.p1, self.p2, self.t = y, v, p1, p2, t"]
    src += _valve_input_source(case, limited, "y", "v", "self.last_valve_input", "    ")
    return "\n".join(src) + "\n"


def _generated_step(case: int, limited: bool) -> Callable:
    """The generated ``step(axis, u, dt)`` for one disturbance case (compiled once per process)."""
    key = (case, limited)
    fn = _GENERATED.get(key)
    if fn is None:
        namespace = {"sqrt": math.sqrt, "atan": math.atan, "TWO_OVER_PI": TWO_OVER_PI}
        exec(compile(_step_source(case, limited), f"<generated RK4, case {case}>", "exec"), namespace)
        fn = _GENERATED[key] = namespace["step"]
    return fn

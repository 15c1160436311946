"""The valve as the controller models it: spool dynamics, orifice gain g3, commands in flight.

Pure math, real-time safe on the per-sample methods (state preallocated).

The emulator's spool (plant_emulator/model.py) is ``xs' = ω (u − xs)`` or
``xs'' = ω² (u − xs) − 2 ζ ω xs'`` with the spool state in volts; a
controller told the same structure in ``model:`` runs this discrete twin,
exact for a command held over each period (zero-order hold), so that its
regressions and predictions see the opening the valve has, not the one it
was asked for.
"""
from __future__ import annotations

import math

_sqrt = math.sqrt


def orifice_roots(p1: float, p2: float, opening_positive: bool, ps: float, pr: float) -> tuple[float, float]:
    """``(R1, R2)``: the square roots of the pressure drops across the two metering edges
    for one direction of the opening (spec §4).  A chamber at a pressure rail has no
    flow authority in that direction: its root is 0."""
    if opening_positive:
        return (_sqrt(ps - p1) if p1 < ps else 0.0), (_sqrt(p2 - pr) if p2 > pr else 0.0)
    return (_sqrt(p1 - pr) if p1 > pr else 0.0), (_sqrt(ps - p2) if p2 < ps else 0.0)


def g3_of(p1: float, p2: float, v1: float, v2: float, opening_positive: bool, ps: float, pr: float,
          a1: float, a2: float, g: float, be: float) -> float:
    """``g3 = (A1 R1/V1 + A2 R2/V2) g βe`` for one direction of the opening (spec §4, eq. 6).

    The result is floored at 1e-9 so that dividing by it stays finite.
    """
    r1, r2 = orifice_roots(p1, p2, opening_positive, ps, pr)
    g3 = (a1 * r1 / v1 + a2 * r2 / v2) * g * be
    return g3 if g3 > 1e-9 else 1e-9


def _expm2(a00: float, a01: float, a10: float, a11: float) -> tuple[float, float, float, float]:
    """exp of a 2×2 matrix by scaling and squaring a Taylor series (set-up only)."""
    norm = max(abs(a00) + abs(a01), abs(a10) + abs(a11))
    s = max(0, int(math.ceil(math.log2(norm))) + 4) if norm > 0.0 else 0
    k = 2.0 ** -s
    b00, b01, b10, b11 = a00 * k, a01 * k, a10 * k, a11 * k
    e00, e01, e10, e11 = 1.0, 0.0, 0.0, 1.0
    t00, t01, t10, t11 = 1.0, 0.0, 0.0, 1.0
    for n in range(1, 20):
        t00, t01, t10, t11 = ((t00 * b00 + t01 * b10) / n, (t00 * b01 + t01 * b11) / n,
                              (t10 * b00 + t11 * b10) / n, (t10 * b01 + t11 * b11) / n)
        e00, e01, e10, e11 = e00 + t00, e01 + t01, e10 + t10, e11 + t11
    for _ in range(s):
        e00, e01, e10, e11 = (e00 * e00 + e01 * e10, e00 * e01 + e01 * e11,
                              e10 * e00 + e11 * e10, e10 * e01 + e11 * e11)
    return e00, e01, e10, e11


class SpoolModel:
    """Discrete twin of the spool: ``advance(u)`` moves it one period under command ``u``.

    ``position`` is the spool state in volts (the opening ``u`` would give
    without dynamics); ``rate`` its derivative (second order only).  With
    ``order == "none"`` the position is the command itself.
    """

    # Never rebound after construction: the rig step takes their values (runtime.control.fuse).
    fixed_attributes = frozenset(("order", "omega", "damping", "_phi", "_gam", "coefficients"))

    def __init__(self, order: str, bandwidth_hz: float, damping: float, period_s: float):
        self.order = order
        w = 2.0 * math.pi * bandwidth_hz
        self.omega = w
        self.damping = damping
        ts = period_s
        if order == "first":
            e = math.exp(-w * ts)
            self._phi = (e, 0.0, 0.0, 0.0)
            self._gam = (1.0 - e, 0.0)
        elif order == "second":
            a00, a01, a10, a11 = 0.0, 1.0, -w * w, -2.0 * damping * w
            p00, p01, p10, p11 = _expm2(a00 * ts, a01 * ts, a10 * ts, a11 * ts)
            # Γ = A⁻¹ (Φ − I) B with B = (0, ω²): A⁻¹ = [[a11, −a01], [−a10, a00]] / det.
            det = a00 * a11 - a01 * a10
            m00, m01, m10, m11 = p00 - 1.0, p01, p10, p11 - 1.0
            c0, c1 = m01 * w * w, m11 * w * w  # (Φ − I)·B
            self._phi = (p00, p01, p10, p11)
            if det != 0.0:
                self._gam = ((a11 * c0 - a01 * c1) / det, (-a10 * c0 + a00 * c1) / det)
            else:
                # ω² underflowed (a spool below ~1e-154 rad/s, which the schema takes):
                # B = −A·e1, so Γ = ∫e^(Aτ)dτ·B = (I − Φ)·e1, the same integral without A⁻¹.
                self._gam = (-m00, -m10)
        else:
            self._phi = (0.0, 0.0, 0.0, 0.0)
            self._gam = (1.0, 0.0)
        # Φ and Γ in one tuple, for callers that write :meth:`advance` out (the estimator's update).
        self.coefficients = self._phi + self._gam
        self.reset()

    def reset(self) -> None:
        self.position = 0.0
        self.rate = 0.0

    def advance(self, u: float) -> float:
        """State after one period with ``u`` held; returns the new position. Real-time safe."""
        p00, p01, p10, p11 = self._phi
        g0, g1 = self._gam
        x, r = self.position, self.rate
        self.position = p00 * x + p01 * r + g0 * u
        self.rate = p10 * x + p11 * r + g1 * u
        return self.position

    def gain(self, omega: float) -> float:
        """|S(jω)| of the spool (for the loop-shaping rule)."""
        r = omega / self.omega
        if self.order == "first":
            return 1.0 / math.sqrt(1.0 + r * r)
        if self.order == "second":
            return 1.0 / math.sqrt((1.0 - r * r) ** 2 + (2.0 * self.damping * r) ** 2)
        return 1.0

    def phase_lag_rad(self, omega: float) -> float:
        """Phase lag of the spool at ``omega`` rad/s (for the loop-shaping rule)."""
        if self.order == "first":
            return math.atan(omega / self.omega)
        if self.order == "second":
            r = omega / self.omega
            return math.atan2(2.0 * self.damping * r, 1.0 - r * r)
        return 0.0


class CommandHistory:
    """The last commands sent, newest last: ``sent(i)`` is the command sent ``i`` cycles ago (i ≥ 1).

    A ring buffer of fixed length; :meth:`push` is real-time safe.
    """

    # Never rebound after construction: the rig step takes their values (runtime.control.fuse).
    fixed_attributes = frozenset(("buf", "size"))  # the list (its entries and ``head`` change)

    def __init__(self, length: int):
        self.buf = [0.0] * max(1, length)
        self.size = len(self.buf)  # never changes
        self.head = 0  # index of the oldest entry (next to overwrite)

    def reset(self) -> None:
        self.buf[:] = [0.0] * len(self.buf)
        self.head = 0

    def push(self, u: float) -> None:
        self.buf[self.head] = u
        self.head = (self.head + 1) % self.size

    def sent(self, cycles_ago: int) -> float:
        """Command sent ``cycles_ago`` cycles before the current one (1 = the last one)."""
        return self.buf[(self.head - cycles_ago) % self.size]

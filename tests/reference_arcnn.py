"""The paper's ARCNN written line by line from the spec (shared/spec/arcnn-control.md §4).

A reference for tests only: it imports nothing from the runtime, is written
for reading, not speed, and follows the spec's order of operations and its
names.  tests/test_reference_arcnn.py checks that the production controller
(runtime/control/direct.py with configs/paper.yaml) gives the same commands.

Discrete time as the spec prescribes: every estimate is integrated with the
sample period and clipped to its bounds (eq. 11); the rates in α̇2c are the
ones the clipping lets through.
"""
from __future__ import annotations

import math


def x1d_and_derivatives(t: float, a: float = 0.01) -> tuple[float, float, float, float]:
    """``x1d = sin(t)·(1 − exp(−a t³))`` and its first three time derivatives (spec §2)."""
    if t <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    e = math.exp(-a * t ** 3)
    w0 = 1.0 - e
    w1 = 3.0 * a * t ** 2 * e
    w2 = (6.0 * a * t - 9.0 * a ** 2 * t ** 4) * e
    w3 = (6.0 * a - 54.0 * a ** 2 * t ** 3 + 27.0 * a ** 3 * t ** 6) * e
    s0, s1, s2, s3 = math.sin(t), math.cos(t), -math.sin(t), -math.cos(t)
    return (s0 * w0,
            s1 * w0 + s0 * w1,
            s2 * w0 + 2.0 * s1 * w1 + s0 * w2,
            s3 * w0 + 3.0 * s2 * w1 + 3.0 * s1 * w2 + s0 * w3)


def Sf(v: float) -> float:
    return (2.0 / math.pi) * math.atan(1000.0 * v)


def dSf(v: float) -> float:
    return (2.0 / math.pi) * 1000.0 / (1.0 + (1000.0 * v) ** 2)


def clip(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


class ReferenceArcnn:
    """Spec §4: ``step(t, x1, x2, P1, P2)`` returns ``u``; ``centres=()`` gives ARC."""

    def __init__(self, *, k1, k2, k3, gamma1, gamma2, theta_min, theta_max, theta0, centres, b, w0,
                 w_min, w_max, Ts, m=40.0, A1=2e-4, A2=2e-4, V01=1e-3, V02=1e-3, beta_e=2e8, g=4e-8,
                 Ps=7e6, Pr=0.0):
        self.k1, self.k2, self.k3 = k1, k2, k3
        self.Gamma1 = list(gamma1)
        self.Gamma2 = gamma2
        self.theta_min, self.theta_max = list(theta_min), list(theta_max)
        self.theta = list(theta0)
        self.c = [tuple(cj) for cj in centres]
        self.b = b
        self.W = [w0] * len(self.c)
        self.W_min, self.W_max = w_min, w_max
        self.Ts = Ts
        self.m, self.A1, self.A2, self.V01, self.V02 = m, A1, A2, V01, V02
        self.beta_e, self.g, self.Ps, self.Pr = beta_e, g, Ps, Pr

    def h(self, x1: float, x2: float) -> list[float]:
        """Eq. 18: ``h_j = exp(−‖x − c_j‖² / (2 b²))``."""
        return [math.exp(-((x1 - c1) ** 2 + (x2 - c2) ** 2) / (2.0 * self.b ** 2)) for c1, c2 in self.c]

    def g3(self, P1: float, P2: float, V1: float, V2: float, u_positive: bool) -> float:
        """``g3 = (A1 R1/V1 + A2 R2/V2)·g·βe`` with R1, R2 of eq. 6 for the sign of ``u``."""
        s_pos, s_neg = (1.0, 0.0) if u_positive else (0.0, 1.0)
        R1 = s_pos * math.sqrt(max(self.Ps - P1, 0.0)) + s_neg * math.sqrt(max(P1 - self.Pr, 0.0))
        R2 = s_pos * math.sqrt(max(P2 - self.Pr, 0.0)) + s_neg * math.sqrt(max(self.Ps - P2, 0.0))
        return (self.A1 * R1 / V1 + self.A2 * R2 / V2) * self.g * self.beta_e

    def step(self, t: float, x1: float, x2: float, P1: float, P2: float) -> float:
        m, k1, k2, k3, Ts = self.m, self.k1, self.k2, self.k3, self.Ts
        A1, A2, beta_e = self.A1, self.A2, self.beta_e
        th, W = self.theta, self.W
        x1d, dx1d, ddx1d, dddx1d = x1d_and_derivatives(t)

        # States and model functions (spec §1).
        x3 = A1 * P1 - A2 * P2
        PL = P1 - P2
        V1 = self.V01 + A1 * x1
        V2 = self.V02 - A2 * x1
        fc = (A1 ** 2 / V1 + A2 ** 2 / V2) * beta_e * x2
        fu = (A1 / V1 + A2 / V2) * beta_e * PL

        # Network (eq. 18) and its gradient.
        h = self.h(x1, x2)
        dh_dx1 = [-hj * (x1 - c1) / self.b ** 2 for hj, (c1, _) in zip(h, self.c)]
        dh_dx2 = [-hj * (x2 - c2) / self.b ** 2 for hj, (_, c2) in zip(h, self.c)]
        Wh = sum(wj * hj for wj, hj in zip(W, h))
        W_dh1 = sum(wj * d for wj, d in zip(W, dh_dx1))
        W_dh2 = sum(wj * d for wj, d in zip(W, dh_dx2))

        # Step 1.
        z1 = x1 - x1d
        x2eq = dx1d - k1 * z1
        z2 = x2 - x2eq
        dx2eq = ddx1d - k1 * (x2 - dx1d)

        # Step 2 (eq. 16, 23).
        alpha2 = m * dx2eq + th[0] * x2 + th[1] * Sf(x2) + th[2] + Wh - k2 * z2
        z3 = x3 - alpha2
        phi2 = [-x2, -Sf(x2), -1.0, 0.0]

        # Step 3: partial derivatives of α2 and the estimated acceleration.
        dx2_hat = (x3 - th[0] * x2 - th[1] * Sf(x2) - th[2] - Wh) / m
        da_dt = m * (dddx1d + k1 * ddx1d) + k2 * (ddx1d + k1 * dx1d)
        da_dx1 = W_dh1 - k1 * k2
        da_dx2 = -m * k1 + th[0] + th[1] * dSf(x2) + W_dh2 - k2
        da_dtheta = [x2, Sf(x2), 1.0, 0.0]

        # Adaptation (eq. 21, 32, 39, 40) with projection (eq. 11).
        phi3 = [da_dx2 / m * x2, da_dx2 / m * Sf(x2), da_dx2 / m, -fu]
        tau1 = [phi2[i] * z2 + phi3[i] * z3 for i in range(4)]
        tau2 = [(da_dx2 / m * z3 - z2) * hj for hj in h]
        theta_new = [clip(th[i] + Ts * self.Gamma1[i] * tau1[i], self.theta_min[i], self.theta_max[i])
                     for i in range(4)]
        W_new = [clip(W[j] + Ts * self.Gamma2 * tau2[j], self.W_min, self.W_max) for j in range(len(W))]
        dtheta = [(theta_new[i] - th[i]) / Ts for i in range(4)]
        dW = [(W_new[j] - W[j]) / Ts for j in range(len(W))]

        # Eq. 29 and 30.
        dalpha2c = (da_dt + da_dx1 * x2 + da_dx2 * dx2_hat
                    + sum(da_dtheta[i] * dtheta[i] for i in range(4))
                    + sum(h[j] * dW[j] for j in range(len(W))))
        N = fc + th[3] * fu + dalpha2c - k3 * z3
        u = N / self.g3(P1, P2, V1, V2, N >= 0.0)

        self.theta, self.W = theta_new, W_new
        self.z = (z1, z2, z3)
        return u

"""Reference trajectories with analytic derivatives up to third order.

Each trajectory is a small object with ``eval(t) -> (x, ẋ, ẍ, x⃛)`` on its
own time axis starting at 0; :class:`Reference` places it in the loop's time
and position (``origin_s``, ``offset_m``) so that arming can start the motion
from the measured position without a step.  Pure math: no I/O, no clock.

The first motion after arming is safe whatever trajectory is configured:

- it starts from rest: every kind either does so by itself (the soft-start
  window of ``paper``/``sines`` with ``ramp_coefficient > 0``, the dwell and
  C³ moves of ``point_to_point``) or is blended in from rest over
  ``ramp_in_s`` by :class:`RampIn` (``x = s(t/T)·x_traj`` with the C³
  smoothstep ``s``: position, velocity, acceleration and jerk all start at
  0); a trajectory that does neither is refused;
- its velocity and acceleration stay within ``velocity_limit_m_s`` and
  ``acceleration_limit_m_s2`` for all time: :func:`reference_bounds` gives
  analytic upper bounds of ``|x|``, ``|ẋ|``, ``|ẍ|`` (ramp-in included) that
  the loader compares with the limits before anything runs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

_sin, _cos, _exp = math.sin, math.cos, math.exp


def _window(t: float, a: float) -> tuple[float, float, float, float]:
    """``f = 1 - exp(-a t³)`` and its first three derivatives (the paper's soft start)."""
    if t <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if a <= 0.0:
        return 1.0, 0.0, 0.0, 0.0
    t2 = t * t
    t3 = t2 * t
    e = math.exp(-a * t3)
    f = 1.0 - e
    f1 = 3.0 * a * t2 * e
    f2 = (6.0 * a * t - 9.0 * a * a * t2 * t2) * e
    f3 = (6.0 * a - 54.0 * a * a * t3 + 27.0 * a * a * a * t3 * t3) * e
    return f, f1, f2, f3


# max over u of |d/du (1 - exp(-u³))| = 3u²·exp(-u³) and of |d²/du²| = |6u - 9u⁴|·exp(-u³):
# the window of ramp coefficient a has sup |f'| = a^(1/3)·_W1, sup |f''| = a^(2/3)·_W2.
_W1 = 3.0 * (2.0 / 3.0) ** (2.0 / 3.0) * math.exp(-2.0 / 3.0)  # 1.17543...
_W2 = 2.1524433  # numerically (2·10⁶ points on [0, 5]), rounded up; tests check it bounds the shape
# max over τ in [0, 1] of |s'(τ)| and |s''(τ)| for s = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷.
_S1 = 35.0 / 16.0
_S2 = 84.0 / (5.0 * math.sqrt(5.0))


def _smoothstep(tau: float) -> tuple[float, float, float, float]:
    """``s(τ)`` = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷ and its first three derivatives in τ (0 and 1 outside)."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0, 0.0
    t2 = tau * tau
    t3 = t2 * tau
    t4 = t3 * tau
    return (t4 * (35.0 - 84.0 * tau + 70.0 * t2 - 20.0 * t3),
            t3 * (140.0 - 420.0 * tau + 420.0 * t2 - 140.0 * t3),
            t2 * (420.0 - 1680.0 * tau + 2100.0 * t2 - 840.0 * t3),
            tau * (840.0 - 5040.0 * tau + 8400.0 * t2 - 4200.0 * t3))


def _product(g, f):
    """Derivatives of ``g·f`` from those of ``g`` and ``f`` (Leibniz)."""
    g0, g1, g2, g3 = g
    f0, f1, f2, f3 = f
    return (
        g0 * f0,
        g1 * f0 + g0 * f1,
        g2 * f0 + 2.0 * g1 * f1 + g0 * f2,
        g3 * f0 + 3.0 * g2 * f1 + 3.0 * g1 * f2 + g0 * f3,
    )


@dataclass(frozen=True)
class TrajectoryConfig:
    """Which reference to track; ``kind`` chooses the parameters that apply.

    - ``paper``: ``amplitude_m * sin(ω t) * (1 - exp(-ramp_coefficient t³))``
      with ω = 2π·frequency_hz; the defaults give the paper's
      ``sin(t)(1 - exp(-0.01 t³))``.
    - ``sines``: ``Σ aᵢ sin(2π fᵢ t + φᵢ)`` under the same soft start.
    - ``point_to_point``: C³ moves (7th-order polynomial, zero velocity,
      acceleration and jerk at both ends) between 0 and ``distance_m``,
      each taking ``move_time_s``, with ``dwell_s`` at either end.

    The first motion (module docstring): ``ramp_in_s`` blends the trajectory
    in from rest after each arming (0: none; then the trajectory must start
    at rest by itself).  ``velocity_limit_m_s`` and ``acceleration_limit_m_s2``
    bound the reference for all time; their defaults are a rig's first
    motion (5 cm/s, 0.5 m/s²), so a configuration that tracks anything
    larger says so.  The loader (runtime.config.tree) checks the bounds
    against :func:`reference_bounds`.
    """

    kind: str = field(default="paper", metadata={"choices": ("paper", "sines", "point_to_point")})
    amplitude_m: float = field(default=1.0, metadata={"range": (0.0, 100.0)})
    frequency_hz: float = field(default=1.0 / (2.0 * math.pi), metadata={"range": (0.0, 1000.0)})
    ramp_coefficient: float = field(default=0.01, metadata={"range": (0.0, 1e6)})
    sine_amplitudes_m: tuple[float, ...] = (0.5, 0.2)
    sine_frequencies_hz: tuple[float, ...] = (0.2, 0.7)
    sine_phases_rad: tuple[float, ...] = (0.0, 0.0)
    distance_m: float = field(default=0.5, metadata={"range": (-100.0, 100.0)})
    move_time_s: float = field(default=2.0, metadata={"range_open": (0.0, 1e6)})
    dwell_s: float = field(default=1.0, metadata={"range": (0.0, 1e6)})
    ramp_in_s: float = field(default=0.0, metadata={"range": (0.0, 3600.0)})
    velocity_limit_m_s: float = field(default=0.05, metadata={"range_open": (0.0, 100.0)})
    acceleration_limit_m_s2: float = field(default=0.5, metadata={"range_open": (0.0, 1e4)})

    def __post_init__(self) -> None:
        from runtime.errors import fail

        n = len(self.sine_amplitudes_m)
        if len(self.sine_frequencies_hz) != n or len(self.sine_phases_rad) != n:
            fail("sine_frequencies_hz", "sine_amplitudes_m, sine_frequencies_hz and "
                 "sine_phases_rad must have the same length")
        if n > 64:
            fail("sine_amplitudes_m", f"{n} sines; allowed at most 64")
        if self.ramp_in_s == 0.0 and not starts_at_rest(self):
            fail("ramp_in_s", f"0, but a {self.kind!r} trajectory with ramp_coefficient "
                 f"{self.ramp_coefficient!r} starts moving with a step; allowed: > 0 s (blend in from rest), "
                 "or ramp_coefficient > 0")


class PaperSine:
    """``A sin(ωt)(1 - exp(-a t³))``, the paper's ``x1d`` by default."""

    # Never rebound after construction: the rig step takes their values (runtime.control.fuse).
    fixed_attributes = frozenset(("amplitude", "omega", "ramp", "_aw", "_naww", "_nawww", "_nr", "_3r", "_6r",
                                  "_9rr", "_54rr", "_27rrr"))

    def __init__(self, amplitude: float = 1.0, omega: float = 1.0, ramp: float = 0.01):
        self.amplitude, self.omega, self.ramp = amplitude, omega, ramp
        # eval runs once per controller step: the constant leading factors of its
        # products are formed here, left to right as eval's expressions form
        # them (so they are the very floats eval would form each time).
        a, w, r = amplitude, omega, ramp
        self._aw, self._naww, self._nawww = a * w, -a * w * w, -a * w * w * w
        self._nr, self._3r, self._6r, self._9rr = -r, 3.0 * r, 6.0 * r, 9.0 * r * r
        self._54rr, self._27rrr = 54.0 * r * r, 27.0 * r * r * r

    def eval(self, t: float) -> tuple[float, float, float, float]:
        wt = self.omega * t
        s, c = _sin(wt), _cos(wt)
        g0, g1, g2, g3 = self.amplitude * s, self._aw * c, self._naww * s, self._nawww * c
        if t <= 0.0 or self.ramp <= 0.0:
            return _product((g0, g1, g2, g3), _window(t, self.ramp))
        # _window(t, ramp) and _product, written out (same operations, same order).
        t2 = t * t
        t3 = t2 * t
        e = _exp(self._nr * t3)
        f0 = 1.0 - e
        f1 = self._3r * t2 * e
        f2 = (self._6r * t - self._9rr * t2 * t2) * e
        f3 = (self._6r - self._54rr * t3 + self._27rrr * t3 * t3) * e
        return (g0 * f0,
                g1 * f0 + g0 * f1,
                g2 * f0 + 2.0 * g1 * f1 + g0 * f2,
                g3 * f0 + 3.0 * g2 * f1 + 3.0 * g1 * f2 + g0 * f3)


class SumOfSines:
    """``Σ aᵢ sin(ωᵢ t + φᵢ)`` under the soft start window."""

    # Never rebound after construction: the rig step takes their values (runtime.control.fuse).
    fixed_attributes = frozenset(("terms", "ramp"))

    def __init__(self, amplitudes, omegas, phases, ramp: float = 0.01):
        self.terms = tuple(zip(amplitudes, omegas, phases))
        self.ramp = ramp

    def eval(self, t: float) -> tuple[float, float, float, float]:
        g0 = g1 = g2 = g3 = 0.0
        for a, w, p in self.terms:
            s, c = math.sin(w * t + p), math.cos(w * t + p)
            g0 += a * s
            g1 += a * w * c
            g2 -= a * w * w * s
            g3 -= a * w * w * w * c
        return _product((g0, g1, g2, g3), _window(t, self.ramp))


class PointToPoint:
    """Back-and-forth C³ moves of ``distance`` with dwells, starting with a dwell."""

    # Never rebound after construction: the rig step takes their values (runtime.control.fuse).
    fixed_attributes = frozenset(("distance", "move_time", "dwell"))

    def __init__(self, distance: float, move_time: float, dwell: float):
        self.distance, self.move_time, self.dwell = distance, move_time, dwell

    def eval(self, t: float) -> tuple[float, float, float, float]:
        if t <= 0.0:
            return 0.0, 0.0, 0.0, 0.0
        T, D, L = self.move_time, self.dwell, self.distance
        cycle = 2.0 * (T + D)
        tc = t % cycle
        if tc < D:
            return 0.0, 0.0, 0.0, 0.0
        if tc < D + T:
            start, sign, tau = 0.0, 1.0, (tc - D) / T
        elif tc < 2.0 * D + T:
            return L, 0.0, 0.0, 0.0
        else:
            start, sign, tau = L, -1.0, (tc - 2.0 * D - T) / T
        # s(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷: the lowest-order polynomial with
        # zero first to third derivatives at both ends.
        t2 = tau * tau
        t3 = t2 * tau
        t4 = t3 * tau
        s0 = t4 * (35.0 - 84.0 * tau + 70.0 * t2 - 20.0 * t3)
        s1 = t3 * (140.0 - 420.0 * tau + 420.0 * t2 - 140.0 * t3)
        s2 = t2 * (420.0 - 1680.0 * tau + 2100.0 * t2 - 840.0 * t3)
        s3 = tau * (840.0 - 5040.0 * tau + 8400.0 * t2 - 4200.0 * t3)
        k = sign * L
        return start + k * s0, k * s1 / T, k * s2 / (T * T), k * s3 / (T * T * T)


class RampIn:
    """``s(t/T)·x(t)`` for ``t < T`` (C³ smoothstep ``s``), ``x(t)`` after: any trajectory from rest."""

    # Never rebound after construction: the rig step takes their values (runtime.control.fuse).
    fixed_attributes = frozenset(("inner", "ramp_s", "inv"))

    def __init__(self, trajectory, ramp_s: float):
        self.inner = trajectory
        self.ramp_s = ramp_s
        self.inv = 1.0 / ramp_s

    def eval(self, t: float) -> tuple[float, float, float, float]:
        g = self.inner.eval(t)
        if t >= self.ramp_s:
            return g
        if t <= 0.0:
            return 0.0, 0.0, 0.0, 0.0
        k = self.inv
        s0, s1, s2, s3 = _smoothstep(t * k)
        return _product(g, (s0, s1 * k, s2 * k * k, s3 * k * k * k))


def starts_at_rest(cfg: TrajectoryConfig) -> bool:
    """True if the trajectory itself leaves 0 with zero velocity and acceleration (no ramp-in needed)."""
    if cfg.kind == "point_to_point":
        return True
    if cfg.kind == "paper" and cfg.amplitude_m == 0.0:
        return True
    if cfg.kind == "sines" and not any(cfg.sine_amplitudes_m):
        return True
    return cfg.ramp_coefficient > 0.0


def reference_bounds(cfg: TrajectoryConfig) -> tuple[float, float, float]:
    """Upper bounds of ``|x|``, ``|ẋ|``, ``|ẍ|`` of the configured reference for all ``t ≥ 0``.

    Analytic (sums of the factors' suprema, Leibniz rule), so they may
    exceed the true maxima, never fall below them.  Includes the ramp-in.
    """
    if cfg.kind == "point_to_point":
        d, tm = abs(cfg.distance_m), cfg.move_time_s
        x, v, a = d, d * _S1 / tm, d * _S2 / (tm * tm)
    else:
        if cfg.kind == "paper":
            terms = [(abs(cfg.amplitude_m), 2.0 * math.pi * cfg.frequency_hz)]
        else:
            terms = [(abs(am), 2.0 * math.pi * f) for am, f in zip(cfg.sine_amplitudes_m, cfg.sine_frequencies_hz)]
        g0 = sum(am for am, _ in terms)
        g1 = sum(am * w for am, w in terms)
        g2 = sum(am * w * w for am, w in terms)
        c = cfg.ramp_coefficient
        f1 = c ** (1.0 / 3.0) * _W1 if c > 0.0 else 0.0
        f2 = c ** (2.0 / 3.0) * _W2 if c > 0.0 else 0.0
        x, v, a = g0, g1 + g0 * f1, g2 + 2.0 * g1 * f1 + g0 * f2
    if cfg.ramp_in_s > 0.0:
        k = 1.0 / cfg.ramp_in_s
        x, v, a = x, v + _S1 * k * x, a + 2.0 * _S1 * k * v + _S2 * k * k * x
    return x, v, a


def make_trajectory(cfg: TrajectoryConfig):
    """The configured trajectory, wrapped in :class:`RampIn` when ``ramp_in_s`` > 0.

    The controllers evaluate ``reference.trajectory`` directly (one call per
    step), so the ramp-in lives in the trajectory object the
    :class:`Reference` holds.
    """
    if cfg.kind == "paper":
        traj = PaperSine(cfg.amplitude_m, 2.0 * math.pi * cfg.frequency_hz, cfg.ramp_coefficient)
    elif cfg.kind == "sines":
        traj = SumOfSines(cfg.sine_amplitudes_m,
                          [2.0 * math.pi * f for f in cfg.sine_frequencies_hz],
                          cfg.sine_phases_rad, cfg.ramp_coefficient)
    else:
        traj = PointToPoint(cfg.distance_m, cfg.move_time_s, cfg.dwell_s)
    return RampIn(traj, cfg.ramp_in_s) if cfg.ramp_in_s > 0.0 else traj


class Reference:
    """A trajectory placed at ``origin_s`` in loop time and ``offset_m`` in position."""

    __slots__ = ("trajectory", "origin_s", "offset_m")

    # ``trajectory`` is never rebound (``restart`` moves the origin and the offset): the rig step
    # takes it as fixed (runtime.control.fuse).
    fixed_attributes = frozenset(("trajectory",))

    def __init__(self, trajectory, origin_s: float = 0.0, offset_m: float = 0.0):
        self.trajectory = trajectory
        self.origin_s = origin_s
        self.offset_m = offset_m

    def eval(self, t: float) -> tuple[float, float, float, float]:
        x, v, a, j = self.trajectory.eval(t - self.origin_s)
        return x + self.offset_m, v, a, j

    def restart(self, t0: float, position_m: float) -> None:
        """Start the trajectory again at loop time ``t0`` from ``position_m`` (a controller's reset)."""
        self.origin_s = t0
        self.offset_m = position_m

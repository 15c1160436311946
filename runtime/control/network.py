"""The RBF disturbance observer's network (spec eq. 18): configuration and evaluation.

Pure math; :meth:`RbfNetwork.evaluate` is real-time safe (fills preallocated lists).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from runtime.errors import fail

_exp = math.exp

#: Most RBF nodes a network may have.  The controller step is linear in the
#: node count and must fit the loop period; the limit is checked before
#: anything is allocated.
MAX_NODES = 1024


@dataclass(frozen=True)
class NetworkConfig:
    """The RBF disturbance observer.

    ``channel``: ``force`` (the paper: the network's output is a force added
    to ``α2``), ``input`` (the rig design: a valve-input-equivalent disturbance
    in volts added at the valve, see docs/controller.md) or ``none`` (ARC).
    The learning rate belongs to the adaptation design (``direct.network_gain``
    is the paper's Γ2, ``indirect.network_gain`` the rig estimator's).
    Node inputs are ``ξᵢ = xᵢ / input_scale[i]`` with ``x = (position,
    velocity)``.  Centres are either listed (``centres``, points in ξ) or
    the tensor grid of ``grid`` (one list of ξ values per input); a grid
    is evaluated separably, which is what keeps a 5×5 network cheap.
    """

    channel: str = field(default="none", metadata={"choices": ("none", "force", "input")})
    input_scale: tuple[float, float] = (1.0, 1.0)
    centres: tuple[tuple[float, float], ...] = ()
    grid: tuple[tuple[float, ...], ...] = ()
    # In units of ξ.  Below 1e-6 no node sees anything but its own centre, and
    # below ~1e-154 the node's 1/(2b²) is 1/0 (b² underflows).
    width: float = field(default=5.0, metadata={"range": (1e-6, 1e6)})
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
        # Sizes before any product is formed: a 2x1500 grid is 2.25 M nodes.
        n = len(self.centres) if self.centres else len(self.grid[0]) * len(self.grid[1])
        if n > MAX_NODES:
            what = "centres" if self.centres else "grid"
            shape = f"{n}" if self.centres else f"{len(self.grid[0])}x{len(self.grid[1])} = {n}"
            fail(what, f"{shape} nodes; allowed at most {MAX_NODES}")
        for i, axis in enumerate(self.grid):
            if not axis:
                fail(f"grid[{i}]", "is empty; allowed: at least one value")
            for j in range(1, len(axis)):
                if not axis[j] > axis[j - 1]:
                    fail(f"grid[{i}]", f"value {j} ({axis[j]!r}) is not above value {j - 1} ({axis[j - 1]!r}); "
                         "allowed: strictly increasing (sorted, no duplicates)")
        if self.centres and len(set(self.centres)) != len(self.centres):
            fail("centres", "lists a centre twice; allowed: distinct points")
        if any(s <= 0.0 for s in self.input_scale):
            fail("input_scale", "must be positive")
        if not self.weight_min <= self.initial_weight <= self.weight_max:
            fail("initial_weight", f"outside [weight_min, weight_max] = [{self.weight_min}, {self.weight_max}]")

    @property
    def size(self) -> int:
        if self.channel == "none":
            return 0
        return len(self.centres) if self.centres else len(self.grid[0]) * len(self.grid[1])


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

    # -- generated, unrolled evaluation ------------------------------------
    # The rig design's step spends most of its time in per-node loops of
    # 16 nodes; CPython pays for the loop, the index and the list access of
    # every node.  The estimator (runtime.control.estimation) and the
    # predictor therefore run straight-line code generated once, here, from
    # the network's own constants: the same operations in the same order as
    # :meth:`evaluate` (tests/test_control_kernels.py compares the two bit for bit).

    def source_lines(self, x1: str, x2: str, indent: str = "    ") -> list[str]:
        """Python lines that set the locals ``h0 … h{n-1}`` to the activations at ``(x1, x2)``.

        ``x1``, ``x2`` are names in the generated function; constants are
        written as literals (``repr`` of a float is exact) or, if not
        finite, read from the namespace :meth:`namespace` returns.
        """
        lit = self._literal
        nk = lit(self._nk)
        # x·1.0 is x to the bit (IEEE 754), so a unit input scale is left out.
        lines = [f"xi1 = {x1}" + (f" * {lit(self.s1)}" if self.s1 != 1.0 else ""),
                 f"xi2 = {x2}" + (f" * {lit(self.s2)}" if self.s2 != 1.0 else "")]
        if self.grid:
            for i, c in enumerate(self.g1):
                lines += [f"d = xi1 - {lit(c)}", f"e1_{i} = _exp({nk} * d * d)"]
            for i, c in enumerate(self.g2):
                lines += [f"d = xi2 - {lit(c)}", f"e2_{i} = _exp({nk} * d * d)"]
            j = 0
            for a in range(len(self.g1)):
                for b in range(len(self.g2)):
                    lines.append(f"h{j} = e1_{a} * e2_{b}")
                    j += 1
        else:
            for j, (c1, c2) in enumerate(self._centres):
                lines += [f"d1 = xi1 - {lit(c1)}", f"d2 = xi2 - {lit(c2)}",
                          f"h{j} = _exp({nk} * (d1 * d1 + d2 * d2))"]
        return [indent + line for line in lines]

    def namespace(self) -> dict:
        """The globals the generated lines need (``_exp``, the non-finite constants)."""
        return {"_exp": _exp, "_inf": math.inf, "_nan": math.nan}

    @staticmethod
    def _literal(x: float) -> str:
        if math.isfinite(x):
            return repr(float(x))
        if math.isnan(x):
            return "_nan"
        return "_inf" if x > 0.0 else "(-_inf)"

    def make_activation(self):
        """``activation(x1, x2, w)``: fills :attr:`h` as ``evaluate(x1, x2, False)`` does and returns
        ``Σ w[j]·h[j]`` summed from 0.0 in node order, unrolled. Real-time safe."""
        n = self.n
        hs = ", ".join(f"h{j}" for j in range(n))
        src = ["def activation(x1, x2, w):", *self.source_lines("x1", "x2"),
               f"    H[:] = ({hs},)",
               f"    {', '.join(f'w{j}' for j in range(n))}, = w",
               "    return 0.0" + "".join(f" + w{j} * h{j}" for j in range(n))]
        ns = self.namespace()
        ns["H"] = self.h
        exec(compile("\n".join(src) + "\n", f"<RBF activation, {n} nodes>", "exec"), ns)
        return ns["activation"]

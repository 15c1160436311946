"""ARC and ARCNN for the valve-controlled cylinder (spec §4; design in docs/controller.md).

Pure math: every controller takes numbers and returns numbers, with no I/O,
no clock and no logging, so lockstep simulation, the real-time daemon and the
unit tests run the very same code.

Two adaptation designs, one module each, one configuration section each:

- ``adaptation: direct`` (:mod:`runtime.control.direct`): the paper's
  Lyapunov laws, eq. 21/32/39/40 (section ``direct:``);
- ``adaptation: indirect`` (:mod:`runtime.control.indirect`): the rig
  design, estimates from filtered prediction errors (section ``indirect:``).

A section the chosen design does not read is refused, not ignored.

One interface for all controllers (the plant model has its twin)::

    ctrl.reset(t0, position_m)          # start the reference at the measured position
    u = ctrl.step(t, position_m, velocity_m_s, p1_pa, p2_pa)   # valve command (V)
    ctrl.z1, ctrl.z2, ctrl.z3, ctrl.theta_hat, ctrl.w_hat, ctrl.disturbance_estimate

``step`` is on the real-time path: it must not allocate beyond a few floats,
log or block.  ``theta_hat`` is the paper's θ = [θ1, θ2, θ3, θ4] = [B, Af,
dn, Ct] (index ``i`` holds θ(i+1)); the rig design adds ``mass_hat`` and the
valve-gain factor ``valve_gain_hat`` (θ5).

ARC is the same controller with the network removed (``network.channel:
none``), so a comparison between the two differs in the network alone.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from runtime.control.model import NominalModel
from runtime.control.network import NetworkConfig
from runtime.control.trajectories import Reference
from runtime.errors import fail

Theta = tuple[float, float, float, float]


@dataclass(frozen=True)
class DirectAdaptation:
    """The paper's laws: ``θ̂̇ = Proj(Γ1 τ1)``, ``Ŵ̇ = Proj(Γ2 τ2)`` (spec §4)."""

    gamma: Theta = (50.0, 20.0, 1e-15, 1e-10)  # Γ1 for θ1..θ4
    network_gain: float = field(default=10.0, metadata={"range": (0.0, 1e12)})  # Γ2 (all nodes)
    # θ̂5 (needs valve_gain_estimate): θ̂̇5 = γ5·g3·u·z3.
    valve_gain_gamma: float = field(default=0.0, metadata={"range": (0.0, 1e6)})
    # Stop integrating every estimate while the command sits on the valve limit.
    freeze_when_saturated: bool = False

    def __post_init__(self) -> None:
        for i, g in enumerate(self.gamma):
            if g < 0.0:
                fail("gamma", f"component {i + 1} (θ{i + 1}) must be >= 0")


@dataclass(frozen=True)
class IndirectAdaptation:
    """The rig design's estimator (docs/controller.md §3)."""

    # Filter bandwidth λ of every regression signal (rad/s).
    filter_rad_s: float = field(default=30.0, metadata={"range_open": (0.0, 1e5)})
    # Memory of the least squares (forgetting time constant, s).
    memory_s: float = field(default=5.0, metadata={"range_open": (0.0, 1e6)})
    # Moving mass among the unknowns of the force equation; bounds as
    # multiples of model.mass_kg, which is also the prior.
    estimate_mass: bool = True
    mass_range: tuple[float, float] = (0.25, 4.0)
    # Prior variances (the inverse of the prior's weight) of m, θ1..θ3 and
    # of θ5, θ4 (θ4 in 1e-12 m⁵/(N·s)): the data outweigh them within a
    # fraction of a second when excited; unexcited, the estimate relaxes to
    # theta_init over minutes.
    mass_p0: float = field(default=100.0, metadata={"range_open": (0.0, 1e12)})
    force_p0: tuple[float, float, float] = (100.0, 100.0, 100.0)
    valve_gain_p0: float = field(default=1.0, metadata={"range_open": (0.0, 1e12)})
    leakage_p0: float = field(default=1.0, metadata={"range_open": (0.0, 1e12)})
    # Network (valve-input channel): normalised gradient on what θ5, θ4
    # leave unexplained; σ-modification and a dead zone against noise.
    network_gain: float = field(default=10.0, metadata={"range": (0.0, 1e6)})
    network_leakage: float = field(default=0.1, metadata={"range": (0.0, 1e3)})
    network_normalisation: float = field(default=1.0, metadata={"range": (0.0, 1e6)})
    network_dead_zone_v: float = field(default=0.0, metadata={"range": (0.0, 10.0)})
    # What the state predictor bridges (docs/controller.md §6): the told
    # sensor latency ("latency"), latency and command delay, or nothing.
    predict: str = field(default="latency", metadata={"choices": ("none", "latency", "latency_and_delay")})
    # Pressures seen by the control law: model prediction from the previous
    # sample plus this share of the innovation (1: the raw measurement).
    pressure_observer_gain: float = field(default=1.0, metadata={"range": (1e-4, 1.0)})

    def __post_init__(self) -> None:
        lo, hi = self.mass_range
        if not 0.0 < lo <= 1.0 <= hi:
            fail("mass_range", f"[{lo}, {hi}] must satisfy 0 < low <= 1 <= high (model.mass_kg is the prior)")
        if any(p <= 0.0 for p in self.force_p0):
            fail("force_p0", "prior variances must be positive")


@dataclass(frozen=True)
class ArcnnConfig:
    """Gains, bounds and the adaptation design of ARC/ARCNN; θ = [B, Af, dn, Ct] (spec §4)."""

    k1: float = field(default=250.0, metadata={"range_open": (0.0, 1e6)})
    k2: float = field(default=100.0, metadata={"range_open": (0.0, 1e7)})
    k3: float = field(default=50.0, metadata={"range_open": (0.0, 1e7)})
    theta_min: Theta = (60.0, -20.0, -50.0, 4e-12)
    theta_max: Theta = (100.0, 20.0, 50.0, 10e-12)
    theta_init: Theta = (60.0, 0.0, 0.0, 4e-12)
    # Valve-gain factor θ̂5 (flow delivered per commanded volt, relative to
    # the model's): estimated or held at valve_gain_init.
    valve_gain_estimate: bool = False
    valve_gain_init: float = field(default=1.0, metadata={"range_open": (0.0, 100.0)})
    valve_gain_min: float = field(default=0.2, metadata={"range_open": (0.0, 100.0)})
    valve_gain_max: float = field(default=2.0, metadata={"range_open": (0.0, 100.0)})
    valve_limit_v: float = field(default=0.0, metadata={"range": (0.0, 1000.0)})
    # Loop shaping (docs/controller.md §5): the gains are scaled down, all by
    # one factor, until the force loop (bandwidth ≈ k1 + k2/m + k3) keeps
    # this phase margin against the told spool and the loop's delays.
    # 0 turns the rule off.
    force_loop_phase_margin_deg: float = field(default=0.0, metadata={"range": (0.0, 85.0)})
    adaptation: str = field(default="direct", metadata={"choices": ("direct", "indirect")})
    direct: DirectAdaptation | None = None
    indirect: IndirectAdaptation | None = None
    network: NetworkConfig = NetworkConfig()

    def __post_init__(self) -> None:
        for i in range(4):
            lo, hi, x0 = self.theta_min[i], self.theta_max[i], self.theta_init[i]
            if not lo <= x0 <= hi:
                fail("theta_init", f"θ{i + 1} = {x0} outside [{lo}, {hi}]")
        if not self.valve_gain_min <= self.valve_gain_init <= self.valve_gain_max:
            fail("valve_gain_init", f"outside [{self.valve_gain_min}, {self.valve_gain_max}]")
        # One design, one section: the other is refused, the chosen one defaults.
        if self.adaptation == "direct":
            if self.indirect is not None:
                fail("indirect", "is read by adaptation: indirect only (this controller uses direct)")
            if self.direct is None:
                object.__setattr__(self, "direct", DirectAdaptation())
            if self.network.channel == "input":
                fail("network.channel", "input is the indirect design's channel; the direct laws use force or none")
            if self.direct.valve_gain_gamma > 0.0 and not self.valve_gain_estimate:
                fail("direct.valve_gain_gamma", "is ignored unless valve_gain_estimate is true")
        else:
            if self.direct is not None:
                fail("direct", "is read by adaptation: direct only (this controller uses indirect)")
            if self.indirect is None:
                object.__setattr__(self, "indirect", IndirectAdaptation())
            if self.network.channel == "force":
                fail("network.channel", "the indirect estimator observes the valve-input channel: use input or none")
            if self.network.channel != "none" and self.network.initial_weight != 0.0:
                fail("network.initial_weight", "the indirect network starts from 0 (it fits what ARC leaves)")

    def without_network(self) -> "ArcnnConfig":
        """This controller as ARC: the same design with the network removed."""
        import dataclasses

        return dataclasses.replace(self, network=NetworkConfig(channel="none"))


def ArcnnController(cfg: ArcnnConfig, model: NominalModel, reference: Reference, period_s: float,
                    loop_delay_cycles: int = 0):
    """The controller of ``cfg``'s design (``DirectArcnn`` or ``IndirectArcnn``).

    ``loop_delay_cycles`` is the loop's own command delay, used when
    ``model`` does not tell one (``model.command_delay_cycles``).
    """
    if cfg.adaptation == "direct":
        return DirectArcnn(cfg, model, reference, period_s)
    return IndirectArcnn(cfg, model, reference, period_s, loop_delay_cycles)


# The designs import nothing from here (their configuration arrives as an argument).
from runtime.control.direct import DirectArcnn  # noqa: E402
from runtime.control.indirect import IndirectArcnn  # noqa: E402

"""The whole configuration tree and its only YAML reader, :func:`load_config`.

Validated once at start-up (runtime.config.schema): a bad value is reported
with its key path and allowed range, and every command exits non-zero before
it touches a bus.  Three levels of checks:

- each section's own ranges and ``__post_init__`` (schema metadata);
- :func:`check_whole`, run by :class:`Config` itself: rules across sections
  that hold for any tree (safe commands inside the valve limits, timeouts of
  at least a few periods, the reference inside the supervisor's envelope,
  the samples a simulation records);
- :func:`validate_whole`, run by :func:`load_config` on every file: what a
  file must say explicitly to be safe (every controller's valve limit, a
  reference within the first-motion limits, whose defaults are a rig's).

The layout and the bus load need files and the bus section:
runtime.app.check_layout_and_bus, run by every subcommand.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from drivers.busconfig import BusConfig
from drivers.e2e import E2EConfig
from drivers.layout import LayoutConfig
from plant_emulator.config import EmulatorConfig, PlantParams, SensorConfig
from runtime.config.schema import build, fail
from runtime.config.sections import ControllerNodeConfig, LoopConfig, RecordConfig
from runtime.config.yamlsafe import apply_sets, read_config_mapping
from runtime.control.arcnn import ArcnnConfig
from runtime.control.model import NominalModel
from runtime.control.registry import REGISTRY
from runtime.control.supervisor import SupervisorConfig
from runtime.control.trajectories import TrajectoryConfig, reference_bounds
from runtime.control.velocity import VelocityConfig
from runtime.frames import LOGICAL_FRAMES

PACKAGE_ROOT = Path(__file__).resolve().parent.parent.parent
CONFIG_DIR = PACKAGE_ROOT / "configs"
if not CONFIG_DIR.is_dir():  # a non-editable install ships them as a package
    from arcnn_hil_configs import CONFIG_DIR
DEFAULT_CONFIG = CONFIG_DIR / "emulated-rig.yaml"

#: Most samples one simulated run records (``sim.duration_s / loop.period_s``).
#: Each sample is a row of about 25 float64 signals, so 2 M samples are about
#: 400 MB per run (and ``sim`` runs one per core at once); checked before
#: anything is allocated.  2000 s at 1 kHz, 200 s at 10 kHz.
MAX_SIM_SAMPLES = 2_000_000
#: A safe command holds the spool at (or near) its null: at most this
#: fraction of the valve's limit (a null-bias offset, never a motion command).
SAFE_COMMAND_FRACTION = 0.1
#: Safe-command bound when no valve limit is configured at all (idealised configs).
SAFE_COMMAND_NO_LIMIT_V = 1.0
#: The supervisor's sensor timeout spans at least this many loop periods (as
#: the emulator's command timeout does): one late frame must not trip it.
MIN_TIMEOUT_PERIODS = 3


@dataclass(frozen=True)
class SimConfig:
    # How `arcnn-hil sim` joins plant and controller by default: over the
    # in-process CAN bus (lockstep) or directly (the paper's idealised loop).
    transport: str = field(default="bus", metadata={"choices": ("bus", "direct")})
    duration_s: float = field(default=20.0, metadata={"range_open": (0.0, 1e6)})
    # Start of the steady window over which errors are reported (paper: 10 s of 20 s).
    steady_start_s: float = field(default=10.0, metadata={"range": (0.0, 1e6)})
    # A run counts as diverged above this |error| or |command|.
    divergence_error_m: float = field(default=0.5, metadata={"range_open": (0.0, 1e3)})
    divergence_command_v: float = field(default=1000.0, metadata={"range_open": (0.0, 1e9)})

    def __post_init__(self) -> None:
        if self.steady_start_s >= self.duration_s:
            fail("steady_start_s", f"must be below duration_s = {self.duration_s}")


@dataclass(frozen=True)
class RobustnessConfig:
    """What ``arcnn-hil robustness`` expects of this configuration (read by nothing else).

    ``paper``: every ARCNN row within the paper's figure; ``bounded``: the
    loop must only stay stable and bounded (steady maximum error at most
    ``bounded_error_m``), for rows that tell the controller something wrong
    on purpose (a latency off by one cycle).  ``note`` is printed with the row.
    """

    expect: str = field(default="paper", metadata={"choices": ("paper", "bounded")})
    bounded_error_m: float = field(default=5e-3, metadata={"range_open": (0.0, 1.0)})
    note: str = ""


def _arc_effective(self) -> ArcnnConfig:
    """ARC's settings: ARCNN's minus the network when ``arc_from_arcnn``, else its own section."""
    if self.arc_from_arcnn:
        return self.arcnn.without_network()
    return self.arc


#: The registered controllers' names (runtime.control.registry), for the floors above.
CONTROLLER_NAMES: tuple[str, ...] = tuple(REGISTRY)


def _controllers_post_init(self) -> None:
    # ARC's own section is read only when it is not derived from ARCNN's: refuse it otherwise.
    if self.arc_from_arcnn and self.arc is not None:
        fail("arc", "is ignored while arc_from_arcnn is true (ARC = arcnn without its network); "
             "remove it or set arc_from_arcnn: false")
    if not self.arc_from_arcnn and self.arc is None:
        fail("arc", "is required when arc_from_arcnn is false")


def _section(name, spec):
    if name == "arc":  # optional: see _controllers_post_init
        return (name, ArcnnConfig | None, field(default=None))
    return (name, spec.config_type, field(default_factory=spec.config_type))


# One section per registered controller (runtime.control.registry), plus the
# velocity source they share and ARC's link to ARCNN.
ControllersConfig = dataclasses.make_dataclass(
    "ControllersConfig",
    [_section(name, spec) for name, spec in REGISTRY.items()]
    + [("arc_from_arcnn", bool, field(default=True)),
       # The paper's idealised loop has no valve limit; every other file must
       # give each controller's valve_limit_v (validate_whole).  Refused by
       # the subcommands that drive a valve in real time (runtime.app).
       ("valve_unlimited", bool, field(default=False)),
       ("velocity", VelocityConfig, field(default_factory=VelocityConfig))],
    frozen=True,
    namespace={"arc_effective": _arc_effective, "__post_init__": _controllers_post_init,
               "__doc__": "Every registered controller's section; ``arc_from_arcnn`` makes ARC = ARCNN "
                          "minus its network (and then ``arc`` is refused).", "__module__": __name__},
)


@dataclass(frozen=True)
class Config:
    name: str = "unnamed"
    loop: LoopConfig = LoopConfig()
    plant: PlantParams = PlantParams()
    sensors: SensorConfig = SensorConfig()
    model: NominalModel = NominalModel()
    controllers: ControllersConfig = ControllersConfig()
    trajectory: TrajectoryConfig = TrajectoryConfig()
    sim: SimConfig = SimConfig()
    bus: BusConfig = BusConfig()
    layout: LayoutConfig = LayoutConfig()
    e2e: E2EConfig = E2EConfig()
    emulator: EmulatorConfig = EmulatorConfig()
    node: ControllerNodeConfig = ControllerNodeConfig()
    supervisor: SupervisorConfig = SupervisorConfig()
    record: RecordConfig = RecordConfig()
    robustness: RobustnessConfig = RobustnessConfig()
    source_path: str = ""

    def __post_init__(self) -> None:
        check_whole(self)
        for name in self.layout.can_ids:
            if name not in LOGICAL_FRAMES:
                close = difflib.get_close_matches(name, list(LOGICAL_FRAMES), n=1)
                fail(f"layout.can_ids.{name}", "unknown frame" + (f"; did you mean {close[0]!r}?" if close
                                                                  else f"; known: {sorted(LOGICAL_FRAMES)}"))
        if self.sim.transport == "bus" and self.loop.command_delay_cycles < 1:
            fail("loop.command_delay_cycles", "a CAN loop has at least one cycle of delay; "
                 "set sim.transport: direct for a delay-free idealised loop")
        # Checks across sections: each needs the loop period or another section.
        period = self.loop.period_s
        sample_period = self.emulator.free_period_s or period
        if self.emulator.command_timeout_s < 3 * sample_period:
            fail("emulator.command_timeout_s", f"{self.emulator.command_timeout_s!r} is below 3 sample periods "
                 f"({3 * sample_period:g} s): one late frame would centre the valve")
        sup = self.supervisor
        for key in ("bus_error_window_s", "foreign_sender_window_s"):
            if getattr(sup, key) < period:
                fail(f"supervisor.{key}", f"{getattr(sup, key)!r} is shorter than one loop period ({period:g} s)")
        if sup.foreign_sender_frames <= self.e2e.max_delta:
            fail("supervisor.foreign_sender_frames", f"{sup.foreign_sender_frames} must exceed e2e.max_delta = "
                 f"{self.e2e.max_delta}: a sender restart alone repeats up to that many counters")


def valve_limits(cfg: Config) -> dict[str, float]:
    """Each registered controller's valve limit (V; 0 = none), by the key path that sets it."""
    out = {}
    for name in REGISTRY:
        if name == "arc" and cfg.controllers.arc_from_arcnn:
            continue  # ARC = ARCNN minus its network: ARCNN's limit
        section = getattr(cfg.controllers, name)
        if hasattr(section, "valve_limit_v"):
            out[f"controllers.{name}.valve_limit_v"] = section.valve_limit_v
    return out


def _max_cycles(name: str) -> int:
    return next(f for f in dataclasses.fields(NominalModel) if f.name == name).metadata["range"][1]


#: The most whole periods of told latency and delay (the ranges of model.*_cycles).
_MODEL_MAX_CYCLES = {"latency": _max_cycles("sensor_latency_cycles"), "delay": _max_cycles("command_delay_cycles")}


def _indirect_sections(cfg: Config):
    """``(key path, ArcnnConfig)`` of every controller section that runs the indirect estimator."""
    for name in REGISTRY:
        if name == "arc" and cfg.controllers.arc_from_arcnn:
            continue  # ARC = ARCNN minus its network: ARCNN's estimator
        section = getattr(cfg.controllers, name)
        if getattr(section, "adaptation", None) == "indirect":
            yield f"controllers.{name}", section


def _safe_bound(limit_v: float) -> tuple[float, str]:
    if limit_v > 0.0:
        return SAFE_COMMAND_FRACTION * limit_v, f"{SAFE_COMMAND_FRACTION:.0%} of the valve limit {limit_v:g} V"
    return SAFE_COMMAND_NO_LIMIT_V, "no valve limit configured"


def check_whole(cfg: Config) -> None:
    """Rules across sections that every tree must meet (also after ``dataclasses.replace``).

    Pure and cheap: no files.  Each failure names the key that is out of
    line and what is allowed, in one line.
    """
    period = cfg.loop.period_s
    sup, emu = cfg.supervisor, cfg.emulator
    limits = [v for v in valve_limits(cfg).values() if v > 0.0]
    ctrl_limit = min(limits) if limits else 0.0
    # Safe commands: the spool's null, inside every limit that applies to them.
    bound, why = _safe_bound(ctrl_limit)
    if not (math.isfinite(sup.safe_command_v) and abs(sup.safe_command_v) <= bound):
        fail("supervisor.safe_command_v", f"{sup.safe_command_v!r} V; allowed [{-bound:g}, {bound:g}] V ({why})")
    plant_limit = cfg.plant.valve_input_limit_v or ctrl_limit
    bound, why = _safe_bound(plant_limit)
    if not (math.isfinite(emu.safe_command_v) and abs(emu.safe_command_v) <= bound):
        fail("emulator.safe_command_v", f"{emu.safe_command_v!r} V; allowed [{-bound:g}, {bound:g}] V ({why})")
    # The supervisor's envelope (its ranges' order: SupervisorConfig itself), timeouts of a few cycles.
    if sup.sensor_timeout_s < MIN_TIMEOUT_PERIODS * period:
        fail("supervisor.sensor_timeout_s", f"{sup.sensor_timeout_s!r} s; allowed at least "
             f"{MIN_TIMEOUT_PERIODS} loop periods ({MIN_TIMEOUT_PERIODS * period:g} s)")
    if not sup.arm_velocity_max_m_s < sup.velocity_limit_m_s:
        fail("supervisor.arm_velocity_max_m_s", f"{sup.arm_velocity_max_m_s!r} m/s; allowed: below "
             f"velocity_limit_m_s = {sup.velocity_limit_m_s!r} m/s")
    # emulator.command_timeout_s against the sample period: Config.__post_init__.
    if cfg.node.gather_deadline_fraction > cfg.node.gather_cap_fraction:
        fail("node.gather_deadline_fraction", f"{cfg.node.gather_deadline_fraction!r}; allowed: at most "
             f"gather_cap_fraction = {cfg.node.gather_cap_fraction!r}")
    # The reference must be trackable inside the envelope: a trajectory that
    # needs more than the supervisor allows faults on every run.
    x_max, v_max, _ = reference_bounds(cfg.trajectory)
    half_span = 0.5 * (sup.position_max_m - sup.position_min_m)
    if x_max > half_span:
        fail("trajectory", f"moves up to {x_max:.4g} m from where it arms; allowed at most half the "
             f"supervisor's position range ({half_span:.4g} m)")
    if v_max >= sup.velocity_limit_m_s:
        fail("trajectory", f"reaches up to {v_max:.4g} m/s; allowed: below supervisor.velocity_limit_m_s "
             f"= {sup.velocity_limit_m_s!r} m/s")
    # The estimator's regression filter a = 1 - exp(-λ Ts) is a discrete
    # pole: above the Nyquist rate it means nothing, and from λ Ts ≈ 37 on
    # 1 - a rounds to 0 and its backward difference a / ((1 - a) Ts) divides by it.
    # Its least squares forget by μ = 1 - Ts/memory_s per sample: μ ≤ 0 (a memory of
    # at most one period) loses R ≥ R0, and a pivot of zero divides (ZeroDivisionError).
    for key, section in _indirect_sections(cfg):
        ind = section.indirect
        nyquist = math.pi / period
        if not ind.filter_rad_s < nyquist:
            fail(f"{key}.indirect.filter_rad_s", f"{ind.filter_rad_s!r} rad/s; allowed (0, {nyquist:.6g}) "
                 f"rad/s, below the Nyquist rate π/loop.period_s at loop.period_s = {period:g} s")
        if not ind.memory_s > period:
            fail(f"{key}.indirect.memory_s", f"{ind.memory_s!r} s; allowed ({period:g}, 1e+06) s, longer than "
                 f"one loop period (loop.period_s = {period:g} s): the forgetting factor 1 - period/memory "
                 "must be positive")
    # Told latency and delay in seconds are whole periods in the controller, which
    # predicts over them every sample: no more than the *_cycles keys allow.
    model = cfg.model
    for key, seconds, cycles, limit in (
            ("sensor_latency_s", model.sensor_latency_s, model.latency_cycles(period), _MODEL_MAX_CYCLES["latency"]),
            ("command_delay_s", model.command_delay_s, model.delay_cycles(period, 0), _MODEL_MAX_CYCLES["delay"])):
        if seconds is not None and cycles > limit:
            fail(f"model.{key}", f"{seconds!r} s is {cycles} loop periods; allowed [0, {limit * period:g}] s, at most "
                 f"{limit} periods (as the *_cycles key) at loop.period_s = {period:g} s")
    # Resources: what `sim` would allocate.
    samples = cfg.sim.duration_s / period
    if samples > MAX_SIM_SAMPLES:
        fail("sim.duration_s", f"{cfg.sim.duration_s!r} s at loop.period_s {period:g} s is {samples:.0f} samples "
             f"to record; allowed at most {MAX_SIM_SAMPLES} ({MAX_SIM_SAMPLES * period:g} s at this period)")


def validate_whole(cfg: Config) -> Config:
    """What a configuration file must say explicitly to be safe; returns ``cfg``.

    - every controller's ``valve_limit_v`` (0, the dataclass default, is "no
      limit"), unless ``controllers.valve_unlimited: true`` (the paper's
      idealised loop, refused by the real-time subcommands);
    - a reference within ``trajectory.velocity_limit_m_s`` and
      ``acceleration_limit_m_s2``, whose defaults are a rig's first motion.
    """
    unlimited = cfg.controllers.valve_unlimited
    for key, limit in valve_limits(cfg).items():
        if limit <= 0.0 and not unlimited:
            fail(key, f"{limit!r} means no valve limit; allowed (0, 1000] V, the valve's input range, or "
                 "controllers.valve_unlimited: true (idealised simulation only)")
    traj = cfg.trajectory
    _, v_max, a_max = reference_bounds(traj)
    if v_max > traj.velocity_limit_m_s:
        fail("trajectory.velocity_limit_m_s", f"the {traj.kind!r} reference reaches up to {v_max:.4g} m/s; "
             f"allowed at most velocity_limit_m_s = {traj.velocity_limit_m_s!r} m/s (or a smaller, slower motion)")
    if a_max > traj.acceleration_limit_m_s2:
        fail("trajectory.acceleration_limit_m_s2", f"the {traj.kind!r} reference reaches up to {a_max:.4g} m/s²; "
             f"allowed at most acceleration_limit_m_s2 = {traj.acceleration_limit_m_s2!r} m/s² (or a smaller, "
             "slower motion)")
    return cfg


def load_config(path: str | Path | None = None, sets: Iterable[str] = ()) -> Config:
    """Read and validate a YAML configuration; :data:`DEFAULT_CONFIG` when ``path`` is None.

    The file (and its ``extends:`` bases) goes through the hardened reader
    (:mod:`runtime.config.yamlsafe`), then each ``KEY=VALUE`` of ``sets``
    (``--set``) is applied, and the result is validated as a whole: a
    ``--set`` value is checked like the same value in the file.  Every error
    is a :class:`~runtime.errors.ConfigError` with a one-line text.
    """
    path = Path(path) if path is not None else DEFAULT_CONFIG
    data = apply_sets(read_config_mapping(path), sets)
    data["source_path"] = str(path)
    return validate_whole(build(Config, data))

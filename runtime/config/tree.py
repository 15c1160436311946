"""The whole configuration tree and its only YAML reader, :func:`load_config`.

Validated once at start-up (runtime.config.schema): a bad value is reported
with its key path and allowed range, and every command exits non-zero before
it touches a bus.
"""
from __future__ import annotations

import dataclasses
import difflib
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
from runtime.control.trajectories import TrajectoryConfig
from runtime.control.velocity import VelocityConfig
from runtime.frames import LOGICAL_FRAMES

PACKAGE_ROOT = Path(__file__).resolve().parent.parent.parent
CONFIG_DIR = PACKAGE_ROOT / "configs"
if not CONFIG_DIR.is_dir():  # a non-editable install ships them as a package
    from arcnn_hil_configs import CONFIG_DIR
DEFAULT_CONFIG = CONFIG_DIR / "emulated-rig.yaml"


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
    return build(Config, data)

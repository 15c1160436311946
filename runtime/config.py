"""The whole configuration tree and its only YAML reader, :func:`load_config`.

Validated once at start-up (runtime.configschema): a bad value is reported
with its key path and allowed range, and every command exits non-zero before
it touches a bus.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from drivers.bus import BusConfig
from drivers.e2e import E2EConfig
from drivers.layout import LayoutConfig
from plant_emulator.model import PlantParams
from plant_emulator.node import EmulatorConfig
from plant_emulator.sensors import SensorConfig
from runtime.configschema import ConfigError, build, fail
from runtime.control.arcnn import ArcnnConfig
from runtime.control.model import NominalModel
from runtime.control.pid import PidConfig
from runtime.control.velocity import VelocityConfig
from runtime.node import ControllerNodeConfig
from runtime.control.supervisor import SupervisorConfig
from runtime.timing import LoopConfig
from runtime.control.trajectories import TrajectoryConfig

PACKAGE_ROOT = Path(__file__).resolve().parent.parent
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
class ControllersConfig:
    """All three controllers; ``arc_from_arcnn`` makes ARC = ARCNN minus its network.

    ``arc`` is read only when ``arc_from_arcnn`` is false (and then required).
    """

    arcnn: ArcnnConfig = ArcnnConfig()
    arc: ArcnnConfig | None = None
    arc_from_arcnn: bool = True
    pid: PidConfig = PidConfig()
    velocity: VelocityConfig = VelocityConfig()

    def __post_init__(self) -> None:
        if self.arc_from_arcnn and self.arc is not None:
            fail("arc", "is ignored while arc_from_arcnn is true (ARC = arcnn without its network); "
                 "remove it or set arc_from_arcnn: false")
        if not self.arc_from_arcnn and self.arc is None:
            fail("arc", "is required when arc_from_arcnn is false")

    def arc_effective(self) -> ArcnnConfig:
        if self.arc_from_arcnn:
            return self.arcnn.without_network()
        return self.arc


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
    source_path: str = ""

    def __post_init__(self) -> None:
        if self.sim.transport == "bus" and self.loop.command_delay_cycles < 1:
            fail("loop.command_delay_cycles", "a CAN loop has at least one cycle of delay; "
                 "set sim.transport: direct for a delay-free idealised loop")


def load_config(path: str | Path | None = None) -> Config:
    """Read and validate a YAML configuration; :data:`DEFAULT_CONFIG` when ``path`` is None."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError("", f"cannot read config {path}: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError("", f"{path}: not valid YAML: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError("", f"{path}: top level must be a mapping")
    data = dict(data)
    data["source_path"] = str(path)
    return build(Config, data)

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
from runtime.controllers import ArcnnConfig, NetworkConfig, NominalModel, PidConfig
from runtime.estimators import VelocityConfig
from runtime.node import ControllerNodeConfig
from runtime.supervisor import SupervisorConfig
from runtime.timing import LoopConfig
from runtime.trajectories import TrajectoryConfig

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
    """All three controllers; ``arc_from_arcnn`` makes ARC = ARCNN minus its network."""

    arcnn: ArcnnConfig = ArcnnConfig()
    arc: ArcnnConfig = ArcnnConfig()
    arc_from_arcnn: bool = True
    pid: PidConfig = PidConfig()
    velocity: VelocityConfig = VelocityConfig()

    def arc_effective(self) -> ArcnnConfig:
        if self.arc_from_arcnn:
            return dataclasses.replace(self.arcnn, network=NetworkConfig(channel="none"))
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

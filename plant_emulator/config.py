"""The emulated rig's configuration sections: plant parameters, sensors, the emulator node.

Plain frozen dataclasses (standard library and :mod:`runtime.errors` only) so that the controller
daemon can load a configuration file that holds them without importing the
emulator's model or node.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from runtime.errors import fail


@dataclass(frozen=True)
class PlantParams:
    """True plant parameters; defaults are the paper's (spec §1 table)."""

    supply_pressure_pa: float = field(default=7e6, metadata={"range_open": (0.0, 1e8)})
    return_pressure_pa: float = field(default=0.0, metadata={"range": (0.0, 1e7)})
    chamber1_dead_volume_m3: float = field(default=1e-3, metadata={"range_open": (0.0, 1.0)})
    chamber2_dead_volume_m3: float = field(default=1e-3, metadata={"range_open": (0.0, 1.0)})
    area1_m2: float = field(default=2e-4, metadata={"range_open": (0.0, 1.0)})
    area2_m2: float = field(default=2e-4, metadata={"range_open": (0.0, 1.0)})
    mass_kg: float = field(default=40.0, metadata={"range_open": (0.0, 1e5)})
    viscous_damping_n_s_m: float = field(default=80.0, metadata={"range": (0.0, 1e6)})
    coulomb_friction_n: float = field(default=10.0, metadata={"range": (0.0, 1e6)})
    nominal_disturbance_n: float = field(default=0.0, metadata={"range": (-1e6, 1e6)})
    leakage_m5_n_s: float = field(default=7e-12, metadata={"range": (0.0, 1e-8)})
    flow_gain: float = field(default=4e-8, metadata={"range_open": (0.0, 1e-3)})
    bulk_modulus_pa: float = field(default=2e8, metadata={"range_open": (0.0, 1e11)})
    # Stroke: position at the end-stops (m).  The paper's trajectory spans ±1 m.
    stroke_min_m: float = field(default=-1.5, metadata={"range": (-100.0, 0.0)})
    stroke_max_m: float = field(default=1.5, metadata={"range": (0.0, 100.0)})
    # Valve input saturation (V); 0 disables it (the paper's configuration).
    valve_input_limit_v: float = field(default=0.0, metadata={"range": (0.0, 1000.0)})
    # Spool dynamics: "none", "first" or "second" order, bandwidth in Hz.
    spool_order: str = field(default="none", metadata={"choices": ("none", "first", "second")})
    spool_bandwidth_hz: float = field(default=200.0, metadata={"range_open": (0.0, 1e5)})
    spool_damping: float = field(default=0.7, metadata={"range_open": (0.0, 10.0)})
    # Initial state; pressures default to Ps/2 (balanced) when left at -1.
    initial_position_m: float = 0.0
    initial_velocity_m_s: float = 0.0
    initial_p1_pa: float = -1.0
    initial_p2_pa: float = -1.0
    # RK4 substeps per sample.
    substeps: int = field(default=2, metadata={"range": (1, 1000)})

    def __post_init__(self) -> None:
        if self.return_pressure_pa >= self.supply_pressure_pa:
            fail("return_pressure_pa", "must be below supply_pressure_pa")
        half = 0.5 * (self.supply_pressure_pa + self.return_pressure_pa)
        for name in ("initial_p1_pa", "initial_p2_pa"):
            p = getattr(self, name)
            if p != -1.0 and not (self.return_pressure_pa <= p <= self.supply_pressure_pa):
                fail(name, f"{p} outside [return_pressure_pa, supply_pressure_pa]")
        if not (self.stroke_min_m <= self.initial_position_m <= self.stroke_max_m):
            fail("initial_position_m", "outside [stroke_min_m, stroke_max_m]")
        for name in ("chamber1_dead_volume_m3", "chamber2_dead_volume_m3"):
            v0 = getattr(self, name)
            a = self.area1_m2 if name.startswith("chamber1") else self.area2_m2
            stroke = self.stroke_max_m if name.startswith("chamber2") else -self.stroke_min_m
            if v0 - a * stroke <= 0.0:
                fail(name, "chamber volume reaches zero inside the stroke")
        object.__setattr__(self, "_half_pressure", half)

    @property
    def p1_initial(self) -> float:
        return self._half_pressure if self.initial_p1_pa == -1.0 else self.initial_p1_pa

    @property
    def p2_initial(self) -> float:
        return self._half_pressure if self.initial_p2_pa == -1.0 else self.initial_p2_pa


@dataclass(frozen=True)
class SensorConfig:
    """Resolution (one LSB), noise standard deviation and range of each channel."""

    position_resolution_m: float = field(default=1e-6, metadata={"range": (0.0, 1.0)})
    velocity_resolution_m_s: float = field(default=1e-6, metadata={"range": (0.0, 1.0)})
    # 16 bits over 0-10 MPa by default.
    pressure_full_scale_pa: float = field(default=10e6, metadata={"range_open": (0.0, 1e9)})
    pressure_bits: int = field(default=16, metadata={"range": (0, 32)})
    position_noise_m: float = field(default=0.0, metadata={"range": (0.0, 1.0)})
    velocity_noise_m_s: float = field(default=0.0, metadata={"range": (0.0, 10.0)})
    pressure_noise_pa: float = field(default=0.0, metadata={"range": (0.0, 1e7)})
    latency_samples: int = field(default=0, metadata={"range": (0, 1000)})
    seed: int = 1

    @property
    def pressure_resolution_pa(self) -> float:
        return self.pressure_full_scale_pa / ((1 << self.pressure_bits) - 1) if self.pressure_bits else 0.0


#: Shortest own sample period in free mode (s): loop.period_s's lower bound.
MIN_FREE_PERIOD_S = 1e-5


@dataclass(frozen=True)
class EmulatorConfig:
    mode: str = field(default="sync", metadata={"choices": ("sync", "free")})
    # Own sample period in free mode (the loop's period when 0).
    free_period_s: float = field(default=0.0, metadata={"range": (0.0, 1.0)})
    # Valve fail-safe after this long without a valid, enabled command.  At
    # least 3 sample periods (checked where the loop period is known, the
    # config tree runtime.config.tree.Config); a second at most: a servo valve
    # left on a stale command for longer is not fail-safe.
    command_timeout_s: float = field(default=0.02, metadata={"range": (1e-4, 1.0)})
    # The spool's null: a small bias at most, never a motion command.
    safe_command_v: float = field(default=0.0, metadata={"range": (-1.0, 1.0)})
    # Largest advance of the SYNC period counter taken as missed periods; a
    # larger jump is a fault (plant_emulator/node.py).
    max_sync_jump: int = field(default=3, metadata={"range": (1, 100)})
    # A second sender of VALVE_COMMAND: this many CRC-valid command frames
    # rejected as repeats/old counters within foreign_sender_window_s (the
    # genuine controller's frames, once an impostor ran its counter ahead)
    # centre the valve until the window has been quiet again.
    foreign_sender_frames: int = field(default=2, metadata={"range": (1, 10_000)})
    foreign_sender_window_s: float = field(default=0.05, metadata={"range_open": (0.0, 10.0)})
    status_period_s: float = field(default=0.1, metadata={"range_open": (0.0, 60.0)})
    # Disturbance case of spec §3 applied by `arcnn-hil plant`.
    case: int = field(default=1, metadata={"range": (1, 4)})
    # Injected faults (tests, fault drills): stop publishing sensor frames after
    # this many samples (-1: never), corrupt every Nth frame's CRC (0: never).
    stop_sensors_after_samples: int = -1
    corrupt_every: int = field(default=0, metadata={"range": (0, 1_000_000)})
    # CPUs for the `arcnn-hil plant` process (empty: the machine's choice).
    cpu_affinity: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        # A sample clock in whole nanoseconds: below loop.period_s's own lower
        # bound the period rounds to 0 ns and every rate derived from it divides by 0.
        if 0.0 < self.free_period_s < MIN_FREE_PERIOD_S:
            fail("free_period_s", f"{self.free_period_s!r} s; allowed 0 (the loop's period) or "
                 f"[{MIN_FREE_PERIOD_S:g}, 1.0] s, as loop.period_s")

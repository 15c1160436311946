import math

import numpy as np
import pytest

from plant_emulator.model import HydraulicAxis, PlantParams
from plant_emulator.sensors import SensorConfig, SensorModel


def run_open_loop(params, case=1, dt=1e-3, duration=20.0):
    axis = HydraulicAxis(params, case)
    ys = []
    for k in range(int(duration / dt)):
        t = k * dt
        # A command that moves the load back and forth without hitting the stops.
        u = 1.5 * math.sin(t) + 0.8 * math.sin(3.1 * t)
        axis.step(u, dt)
        ys.append((axis.y, axis.v, axis.p1, axis.p2))
    return np.array(ys)


def test_rk4_substep_convergence_over_20_s():
    """Halving the substep changes the 20 s trajectory by less than 1 µm (and 1 kPa)."""
    coarse = run_open_loop(PlantParams(substeps=2))
    fine = run_open_loop(PlantParams(substeps=4))
    assert np.max(np.abs(coarse[:, 0] - fine[:, 0])) < 1e-6
    assert np.max(np.abs(coarse[:, 2:] - fine[:, 2:])) < 1e3
    # And the motion is not trivial: it travels tens of centimetres.
    assert np.ptp(coarse[:, 0]) > 0.1


def test_pressures_stay_within_supply_and_return():
    p = PlantParams(stroke_min_m=-0.05, stroke_max_m=0.05)
    axis = HydraulicAxis(p)
    for _ in range(5000):
        axis.step(10.0, 1e-3)  # drive hard into the end-stop
        assert p.return_pressure_pa <= axis.p1 <= p.supply_pressure_pa
        assert p.return_pressure_pa <= axis.p2 <= p.supply_pressure_pa
        assert axis.y <= p.stroke_max_m
    assert axis.y == pytest.approx(p.stroke_max_m)
    assert axis.p1 > 0.9 * p.supply_pressure_pa  # the stalled cylinder builds up supply pressure


def test_valve_input_saturation_and_cases():
    axis = HydraulicAxis(PlantParams(valve_input_limit_v=10.0), case=4)
    axis.y, axis.v = 0.5, 0.4
    assert axis.valve_input_at(4.0, axis.y, axis.v) == pytest.approx(0.5 * 4.0 - 0.5 * 0.5 * 0.4)
    assert axis.valve_input_at(100.0, 0.0, 0.0) == 10.0
    assert HydraulicAxis(PlantParams(), case=3).valve_input_at(2.0, 0.5, 0.4) == pytest.approx(2.0 - 0.1)
    with pytest.raises(ValueError):
        HydraulicAxis(PlantParams(), case=5)


@pytest.mark.parametrize("order", ["first", "second"])
def test_spool_dynamics_lag_then_settle(order):
    fast = HydraulicAxis(PlantParams())
    slow = HydraulicAxis(PlantParams(spool_order=order, spool_bandwidth_hz=20.0))
    fast.step(1.0, 2e-3)
    slow.step(1.0, 2e-3)
    assert slow.v < fast.v  # the spool has not opened yet
    for _ in range(200):
        slow.step(1.0, 1e-3)
    assert slow.spool == pytest.approx(1.0, abs=0.02)


def test_user_load_force_opposes_motion():
    free = HydraulicAxis(PlantParams())
    loaded = HydraulicAxis(PlantParams(), load_force=lambda y, v, t: 200.0)
    for _ in range(500):
        free.step(1.0, 1e-3)
        loaded.step(1.0, 1e-3)
    assert loaded.y < free.y


def test_sensor_quantisation_and_latency():
    s = SensorModel(SensorConfig(latency_samples=2))
    out = [s.sample(1.23456789e-3 * k, 0.0, 3.3e6, 3.4e6) for k in range(5)]
    q = SensorConfig().pressure_resolution_pa
    assert out[4][0] == pytest.approx(round(1.23456789e-3 * 2 / 1e-6) * 1e-6)
    assert out[4][2] / q == pytest.approx(round(out[4][2] / q))
    assert SensorConfig().pressure_resolution_pa == pytest.approx(10e6 / 65535)

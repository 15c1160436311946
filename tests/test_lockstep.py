"""Issue 3: the nodes over python-can's in-process bus, in lockstep."""
import dataclasses

import numpy as np
import pytest

from plant_emulator.node import RUNNING, VALVE_FAILSAFE
from runtime.sim.lockstep import LockstepRig
from runtime.sim.runs import simulate

from conftest import replace_path


def short(cfg, seconds=6.0):
    cfg = replace_path(cfg, "sim.steady_start_s", seconds / 2)
    return replace_path(cfg, "sim.duration_s", seconds)


@pytest.mark.parametrize("controller, case", [("arcnn", 1), ("arcnn", 3), ("pid", 2)])
def test_lockstep_over_bus_equals_direct_within_quantisation(rig_cfg, controller, case):
    cfg = short(rig_cfg)
    bus = simulate(cfg, controller, case, "bus")
    direct = simulate(cfg, controller, case, "direct")
    assert bus.signals.shape == direct.signals.shape
    y_bus, y_dir = bus.column("position_m"), direct.column("position_m")
    # The bus adds only the frame resolution (10 µm/s velocity, 1 Pa, 1 mV): the
    # trajectories agree to a few µm and the figures to a few per cent.  PID
    # sits in a saturating limit cycle that amplifies any difference, so its
    # allowance scales with its (centimetre) error.
    allowance = 5e-6 + 2e-3 * np.max(np.abs(direct.column("error_m")))
    assert np.max(np.abs(y_bus - y_dir)) < allowance
    assert bus.metrics["steady_max_error_m"] == pytest.approx(direct.metrics["steady_max_error_m"], rel=0.1)
    assert bus.metrics["transport"] == "bus"


@pytest.mark.slow
def test_sim_over_bus_meets_control_core_figures(rig_cfg):
    """The acceptance figures over the bus (¼ of the paper's); the suite's fast part shows bus ≈ direct."""
    bounds = {1: 6.5e-5, 2: 7.5e-5, 3: 1.25e-4, 4: 2.5e-4}
    for case, bound in bounds.items():
        m = simulate(rig_cfg, "arcnn", case, "bus").metrics
        assert not m["diverged"]
        assert m["steady_max_error_m"] <= bound


def test_sync_mode_one_sample_per_sync(rig_cfg):
    with LockstepRig(short(rig_cfg, 1.0), "arcnn", 1) as rig:
        for _ in range(250):
            rig.step()
        assert rig.emulator.samples == 250
        assert rig.node.sensors.position_seq == 250
        assert rig.node.sensors.lost_frames() == 0
        assert rig.emulator.catch_up_periods == 0


def test_free_running_mode_publishes_without_sync(rig_cfg):
    cfg = replace_path(short(rig_cfg, 1.0), "node.sync_master", False)
    emu = dataclasses.replace(cfg.emulator, mode="free")
    with LockstepRig(cfg, "arcnn", 1, emulator_cfg=emu) as rig:
        errs = []
        for _ in range(600):
            rig.step()
            errs.append(abs(rig.node.tracking_error_m))
        assert rig.ctrl_link.tx_frames > 0
        # No SYNC was sent, yet the emulator sampled at its own rate and the loop closed.
        assert rig.emulator.samples >= 590
        assert rig.supervisor.armed
        assert max(errs[100:]) < 1e-3


def test_valve_fails_safe_on_command_loss_and_recovers(rig_cfg):
    with LockstepRig(short(rig_cfg, 2.0), "arcnn", 1) as rig:
        for _ in range(500):
            rig.step()
        assert rig.emulator.state == RUNNING
        assert rig.emulator.applied_v != 0.0
        # Commands stop (SYNC continues from another sender): the valve centres.
        timeout_cycles = int(rig.cfg.emulator.command_timeout_s / rig.cfg.loop.period_s)
        sync = rig.node.tx
        for k in range(timeout_cycles + 3):
            rig.clock.t_ns = (rig.k + k) * rig.period_ns
            sync.send("sync", ((rig.k + k) & 0xFF,))
            rig.emulator.poll()
        assert rig.emulator.state == VALVE_FAILSAFE
        assert rig.emulator.applied_v == rig.cfg.emulator.safe_command_v
        assert rig.emulator.failsafe_events == 1
        rig.k += timeout_cycles + 3
        rig.node.link.drain(lambda *f: None, 1000)
        for _ in range(5):
            rig.step()
        assert rig.emulator.state == RUNNING


def test_corrupted_frames_are_rejected_and_counted(rig_cfg):
    with LockstepRig(short(rig_cfg, 1.0), "arcnn", 1) as rig:
        rig.emulator.corrupt_every = 50
        for _ in range(500):
            rig.step()
        assert rig.node.sensors.pos_check.crc_errors == 10
        assert rig.node.sensors.rejected == 10
        assert rig.supervisor.armed  # isolated errors are not a streak


def test_missed_cycles_advance_the_emulated_axis_by_the_sync_counter(rig_cfg):
    """A stalled controller costs the emulated axis real time, as on a rig
    (up to emulator.max_sync_jump periods; more is a fault, tests/test_sync_e2e.py)."""
    with LockstepRig(short(rig_cfg, 1.0), "arcnn", 1) as rig:
        missed = rig.cfg.emulator.max_sync_jump - 1
        assert missed >= 1
        for _ in range(300):
            rig.step()
        rig.k += missed  # cycles that never ran
        for _ in range(50):
            rig.step()
        assert rig.emulator.catch_up_periods == missed
        assert rig.emulator.sync_faults == 0
        assert rig.node.gaps == 1
        assert abs(rig.node.tracking_error_m) < 1e-4

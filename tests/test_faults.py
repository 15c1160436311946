"""Issue 4: every fault, injected in lockstep, gives the safe command within two
cycles and the right latched code; a reset re-arms only once inputs are valid.

Bus faults (BUS_OFF, BUS_ERROR) are fed in as real error frames in
tests/test_bus_faults.py; FOREIGN_SENDER in tests/test_second_sender.py."""
import dataclasses
import math

import pytest

from runtime.sim.lockstep import LockstepRig
from runtime.control.supervisor import Fault, State
from runtime.rt.pacer import FAULT_OVERRUN_STREAK, FakeClock, Pacer

from conftest import replace_path

ARM_AFTER = 10


@pytest.fixture
def rig(rig_cfg):
    cfg = replace_path(rig_cfg, "sim.steady_start_s", 1.0)
    cfg = replace_path(cfg, "sim.duration_s", 5.0)
    sup = dataclasses.replace(cfg.supervisor, auto_enable=True, arm_after_valid_cycles=ARM_AFTER)
    with LockstepRig(cfg, "arcnn", 1, supervisor_cfg=sup) as r:
        valve = []  # every valve frame the emulator received: (command, enabled)
        offer = r.emulator.commands.offer

        def spy(can_id, data, t):
            status = offer(can_id, data, t)
            if status >= 0:
                valve.append((r.emulator.commands.codec.decode(data)))
            return status

        r.emulator.commands.offer = spy
        r.valve_frames = valve
        yield r


def run(rig, n):
    for _ in range(n):
        rig.step()


def assert_safe_within(rig, cycles, code):
    """The fault latches and the valve gets the safe, disabled command within ``cycles``."""
    for i in range(cycles):
        rig.step()
        if rig.supervisor.state == State.FAULT:
            break
    assert rig.supervisor.state == State.FAULT, f"no fault after {cycles} cycles"
    assert rig.supervisor.fault == code
    command, enable = rig.valve_frames[-1]
    assert enable == 0.0
    assert command == pytest.approx(rig.cfg.supervisor.safe_command_v)
    return i + 1


def reset_and_rearm(rig, clear):
    """Reset while the cause persists: no re-arm.  Clear it: re-arm after N valid cycles."""
    rig.supervisor.request_reset()
    run(rig, 3 * ARM_AFTER)
    assert not rig.supervisor.armed
    assert rig.valve_frames[-1][1] == 0.0
    clear()
    rig.supervisor.request_reset()
    run(rig, ARM_AFTER + 3)
    assert rig.supervisor.armed
    assert rig.supervisor.fault == Fault.NONE
    assert rig.valve_frames[-1][1] == 1.0


def test_starts_unarmed_and_arms_after_valid_cycles(rig):
    rig.step()
    assert not rig.supervisor.armed
    assert rig.valve_frames[-1][1] == 0.0
    run(rig, ARM_AFTER)
    assert rig.supervisor.armed
    # Arming starts the trajectory at the measured position: no step in the command.
    assert abs(rig.valve_frames[-1][0]) < 0.5


def test_sensor_timeout(rig):
    run(rig, 300)
    rig.emulator.stop_sensors_after = rig.emulator.samples
    timeout_cycles = rig.supervisor.timeout_cycles
    run(rig, timeout_cycles - 1)
    assert rig.supervisor.armed  # holding the last command while within the timeout
    assert_safe_within(rig, 2, Fault.SENSOR_TIMEOUT)

    def clear():
        rig.emulator.stop_sensors_after = -1
    reset_and_rearm(rig, clear)


def test_nonfinite_plant_silences_its_sensors(rig):
    """A plant integrated past any use (a NaN state, as a 1e-300 kg load gives) publishes no sensor
    frames, so SENSOR_TIMEOUT latches; the codec would have sent NaN as a plausible 0 m, 0 Pa."""
    run(rig, 300)
    rig.plant.axis.v = math.nan
    assert_safe_within(rig, rig.supervisor.timeout_cycles + 2, Fault.SENSOR_TIMEOUT)
    assert rig.emulator.nonfinite_samples >= rig.supervisor.timeout_cycles


def test_crc_error_streak(rig):
    run(rig, 300)
    rig.emulator.corrupt_every = 1
    n = assert_safe_within(rig, rig.cfg.supervisor.e2e_error_streak + 2, Fault.E2E_ERROR_STREAK)
    assert n <= rig.cfg.supervisor.e2e_error_streak + 1

    def clear():
        rig.emulator.corrupt_every = 0
    reset_and_rearm(rig, clear)


@pytest.mark.parametrize("attr, value, code", [
    ("position_offset_m", 2.0, Fault.POSITION_OUT_OF_RANGE),
    ("pressure_offset_pa", 7e6, Fault.PRESSURE_OUT_OF_RANGE),
])
def test_measurement_faults(rig, attr, value, code):
    run(rig, 300)
    setattr(rig.emulator, attr, value)
    assert_safe_within(rig, 2, code)
    reset_and_rearm(rig, lambda: setattr(rig.emulator, attr, 0.0))


def test_tracking_error(rig):
    run(rig, 300)
    rig.emulator.position_offset_m = 0.05  # a 5 cm sensor jump
    assert_safe_within(rig, 2, Fault.TRACKING_ERROR)
    # Re-arming restarts the trajectory at the measured position, so a reset
    # re-arms once inputs are valid even with the offset still there.
    rig.supervisor.request_reset()
    run(rig, ARM_AFTER + 3)
    assert rig.supervisor.armed
    assert abs(rig.node.tracking_error_m) < 1e-3


def test_nonfinite_controller_output(rig):
    run(rig, 300)
    ctrl = rig.control.controller
    real_step = ctrl.step
    ctrl.step = lambda *a: math.nan
    assert_safe_within(rig, 1, Fault.NONFINITE_COMMAND)
    assert math.isfinite(rig.valve_frames[-1][0])
    ctrl.step = real_step
    rig.supervisor.request_reset()
    run(rig, ARM_AFTER + 3)
    assert rig.supervisor.armed


@pytest.mark.parametrize("fault", [Fault.OVERRUN_STREAK, Fault.LOOP_STALL])
def test_loop_faults(rig, fault):
    run(rig, 300)
    rig.node.loop_fault = fault
    assert_safe_within(rig, 1, fault)
    reset_and_rearm(rig, lambda: setattr(rig.node, "loop_fault", Fault.NONE))


def test_transmit_failure_streak(rig):
    run(rig, 300)
    link = rig.ctrl_link
    real_send = link.send
    link.send = lambda *a, **k: False
    streak = rig.cfg.supervisor.tx_failure_streak
    run(rig, (streak + 1) // 2)  # SYNC and command fail: two failures a cycle
    link.send = real_send
    assert_safe_within(rig, 2, Fault.TX_FAILURE_STREAK)
    rig.supervisor.request_reset()
    run(rig, ARM_AFTER + 3)
    assert rig.supervisor.armed


def test_first_fault_wins_and_stays_latched(rig):
    run(rig, 300)
    rig.emulator.position_offset_m = 0.05
    assert_safe_within(rig, 2, Fault.TRACKING_ERROR)
    rig.emulator.position_offset_m = 2.0  # now also out of range
    run(rig, 20)
    assert rig.supervisor.fault == Fault.TRACKING_ERROR  # latched, not overwritten
    rig.emulator.position_offset_m = 0.0
    run(rig, 50)
    assert rig.supervisor.state == State.FAULT  # no reset, no re-arm


def test_pacer_overrun_streak_maps_to_a_latched_fault():
    """The pacer side of the overrun fault, with an injected clock (no sleeps)."""
    clock = FakeClock()
    pacer = Pacer(1_000_000, 0, clock, overrun_fault_streak=3)
    pacer.start()
    for _ in range(10):
        pacer.wait()
        clock.advance(2_500_000)  # compute takes 2.5 periods, all of it on the CPU
        pacer.end_cycle()
    assert pacer.fault & FAULT_OVERRUN_STREAK
    assert pacer.stats.missed_own > 0

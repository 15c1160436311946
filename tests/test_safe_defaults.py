"""Safe by default (issue 9, item 2): no valve limit is refused, a rig template, a first motion
from rest with bounded velocity and acceleration, arming only with the axis at rest.

Each test below failed before the fix it names (see the issue's list).
"""
from __future__ import annotations

import dataclasses
import math

import pytest
import yaml

from conftest import CONFIGS
from runtime.app import EXIT_BUS, EXIT_CONFIG, EXIT_OK
from runtime.cli import main
from runtime.config.tree import load_config, valve_limits
from runtime.control import trajectories as tr
from runtime.control.supervisor import Fault, State, Supervisor, SupervisorConfig
from runtime.control.trajectories import RampIn, TrajectoryConfig, make_trajectory, reference_bounds
from runtime.errors import ConfigError


def write(tmp_path, data, name="c.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return str(p)


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


# ----------------------------------------------------------------------------- no valve limit
@pytest.mark.parametrize("argv", [
    ["check-config"],
    ["sim", "--duration-s", "0.05", "--controller", "pid", "--case", "1"],
    ["control", "--duration-s", "0.05"],
    ["run", "--duration-s", "0.05"],
])
def test_a_bus_only_config_is_refused_by_every_subcommand(tmp_path, capsys, argv):
    """Was: check-config OK, and 17 V commands with the paper's ARCNN and a ±1 m sine."""
    path = write(tmp_path, {"bus": {"interface": "socketcan", "channel": "can0"}})
    assert main([argv[0], "--config", path, *argv[1:]]) == EXIT_CONFIG
    line = one_error_line(capsys)
    assert "controllers.arcnn.valve_limit_v" in line and "no valve limit" in line, line


def test_an_empty_mapping_is_not_a_valid_config(tmp_path, capsys):
    assert main(["check-config", "--config", write(tmp_path, {})]) == EXIT_CONFIG
    assert "valve_limit_v" in one_error_line(capsys)


@pytest.mark.parametrize("controller", ["arcnn", "pid"])
def test_each_controller_needs_its_own_limit(tmp_path, controller):
    data = yaml.safe_load((CONFIGS / "emulated-rig.yaml").read_text())
    data["controllers"][controller]["valve_limit_v"] = 0.0
    with pytest.raises(ConfigError) as info:
        load_config(write(tmp_path, data))
    assert info.value.key_path == f"controllers.{controller}.valve_limit_v"


def test_arc_with_its_own_section_needs_a_limit_too(tmp_path):
    data = yaml.safe_load((CONFIGS / "emulated-rig.yaml").read_text())
    data["controllers"]["arc_from_arcnn"] = False
    data["controllers"]["arc"] = {"k1": 100.0}  # its own section, without a valve limit
    with pytest.raises(ConfigError) as info:
        load_config(write(tmp_path, data))
    assert info.value.key_path == "controllers.arc.valve_limit_v"


def test_the_paper_config_simulates_unlimited_but_drives_no_valve(paper_cfg, capsys):
    assert paper_cfg.controllers.valve_unlimited
    assert all(v == 0.0 for v in valve_limits(paper_cfg).values())  # still the paper's idealised loop
    assert main(["sim", "--config", str(CONFIGS / "paper.yaml"), "--controller", "pid", "--case", "1",
                 "--duration-s", "0.05", "--jobs", "1"]) == EXIT_OK
    capsys.readouterr()
    for command in ("control", "run"):
        assert main([command, "--config", str(CONFIGS / "paper.yaml"), "--duration-s", "0.05"]) == EXIT_CONFIG
        assert "controllers.valve_unlimited" in one_error_line(capsys)


def test_control_refuses_the_papers_direct_adaptation(tmp_path, capsys):
    """The default ArcnnConfig is the paper's direct law, which diverges on a rig."""
    data = yaml.safe_load((CONFIGS / "emulated-rig.yaml").read_text())
    data["controllers"]["arcnn"]["adaptation"] = "direct"
    data["controllers"]["arcnn"]["indirect"] = None
    data["controllers"]["arcnn"]["network"] = {"channel": "none"}
    path = write(tmp_path, data)
    assert main(["control", "--config", path, "--duration-s", "0.05"]) == EXIT_CONFIG
    assert "controllers.arcnn.adaptation" in one_error_line(capsys)
    assert main(["control", "--config", path, "--duration-s", "0.05", "--controller", "arc"]) == EXIT_CONFIG
    assert "controllers.arcnn.adaptation" in one_error_line(capsys)  # ARC = ARCNN minus its network


# ----------------------------------------------------------------------------- rig template
def test_the_rig_template_is_a_cautious_real_rig():
    """Was: no such file (systemd/README installed a nonexistent configs/rig1.yaml)."""
    cfg = load_config(CONFIGS / "rig.yaml")
    assert (cfg.bus.interface, cfg.bus.channel) == ("socketcan", "can0")
    assert not cfg.supervisor.auto_enable
    arcnn = cfg.controllers.arcnn
    assert arcnn.adaptation == "indirect" and arcnn.network.channel == "input" and arcnn.valve_gain_estimate
    assert not cfg.controllers.valve_unlimited
    assert all(0.0 < v <= cfg.plant.valve_input_limit_v for v in valve_limits(cfg).values())
    x, v, a = reference_bounds(cfg.trajectory)
    # A first motion of centimetres at centimetres per second, well inside the envelope.
    assert x <= 0.02 and v <= cfg.trajectory.velocity_limit_m_s <= 0.05 and a <= cfg.trajectory.acceleration_limit_m_s2
    assert x < 0.5 * (cfg.supervisor.position_max_m - cfg.supervisor.position_min_m)
    assert cfg.supervisor.arm_velocity_max_m_s < cfg.supervisor.velocity_limit_m_s


def test_the_rig_template_passes_every_check_up_to_the_bus(capsys):
    """`control` gets as far as opening can0 (exit 3 here: no SocketCAN, or no can0)."""
    assert main(["check-config", "--config", str(CONFIGS / "rig.yaml")]) == EXIT_OK
    assert "note:" not in capsys.readouterr().out  # nothing `control` would refuse
    assert main(["control", "--config", str(CONFIGS / "rig.yaml"), "--duration-s", "0.05"]) == EXIT_BUS


# ----------------------------------------------------------------------------- first motion
KINDS = {
    "paper": TrajectoryConfig(velocity_limit_m_s=2.0, acceleration_limit_m_s2=2.0),
    "paper_no_window_ramped": TrajectoryConfig(ramp_coefficient=0.0, ramp_in_s=3.0, amplitude_m=0.2,
                                               velocity_limit_m_s=1.0, acceleration_limit_m_s2=2.0),
    "sines_phased_ramped": TrajectoryConfig(kind="sines", sine_amplitudes_m=(0.05, 0.02),
                                            sine_frequencies_hz=(0.5, 1.3), sine_phases_rad=(1.0, -2.0),
                                            ramp_coefficient=0.0, ramp_in_s=1.5),
    "p2p_ramped": TrajectoryConfig(kind="point_to_point", distance_m=0.01, move_time_s=0.5, dwell_s=0.0,
                                   ramp_in_s=0.5),
    "p2p": TrajectoryConfig(kind="point_to_point", distance_m=0.01, move_time_s=2.0, dwell_s=1.0),
}


def sampled(cfg, t_end=12.0, h=1e-3):
    traj = make_trajectory(cfg)
    return [traj.eval(k * h) for k in range(int(t_end / h) + 1)]


@pytest.mark.parametrize("name", sorted(KINDS))
def test_every_first_motion_starts_from_rest_within_its_bounds(name):
    cfg = KINDS[name]
    samples = sampled(cfg)
    x0, v0, a0, _ = make_trajectory(cfg).eval(1e-6)
    assert abs(x0) < 1e-12 and abs(v0) < 1e-9 and abs(a0) < 1e-5, (x0, v0, a0)
    bx, bv, ba = reference_bounds(cfg)
    mx = max(abs(s[0]) for s in samples)
    mv = max(abs(s[1]) for s in samples)
    ma = max(abs(s[2]) for s in samples)
    assert mx <= bx and mv <= bv and ma <= ba, ((mx, mv, ma), (bx, bv, ba))
    # An upper bound, but not a useless one (the Leibniz sums are loose by a small factor).
    assert bv <= 4.0 * mv and ba <= 8.0 * ma, ((mx, mv, ma), (bx, bv, ba))


@pytest.mark.parametrize("t", [0.1, 0.7, 1.2, 1.49, 2.9])
def test_the_ramp_in_has_consistent_derivatives(t):
    traj = RampIn(tr.SumOfSines((0.05, 0.02), (3.1, 8.2), (1.0, -2.0), 0.0), 1.5)
    h = 1e-5
    xp, xm = traj.eval(t + h), traj.eval(t - h)
    x = traj.eval(t)
    for k in range(3):
        assert x[k + 1] == pytest.approx((xp[k] - xm[k]) / (2 * h), rel=1e-5, abs=1e-7)


def test_the_ramp_in_hands_over_smoothly_and_then_is_the_trajectory():
    inner = tr.PaperSine(0.2, 1.0, 0.0)
    traj = RampIn(inner, 2.0)
    before, after = traj.eval(2.0 - 1e-9), traj.eval(2.0 + 1e-9)
    for k in range(4):
        assert before[k] == pytest.approx(after[k], abs=1e-6)
    assert traj.eval(5.0) == inner.eval(5.0)


def test_a_trajectory_that_starts_with_a_step_is_refused():
    """Was: sines with phases under ramp_coefficient 0 jumped to Σ aᵢ sin φᵢ on arming."""
    with pytest.raises(ConfigError) as info:
        TrajectoryConfig(kind="sines", sine_phases_rad=(1.0, 0.5), ramp_coefficient=0.0)
    assert info.value.key_path == "ramp_in_s"
    with pytest.raises(ConfigError):
        TrajectoryConfig(kind="paper", ramp_coefficient=0.0)  # a velocity step of A·ω


@pytest.mark.parametrize("traj, key", [
    ({"kind": "paper", "amplitude_m": 1.0, "frequency_hz": 10.0}, "trajectory"),  # 63 m/s
    ({"kind": "paper", "amplitude_m": 0.01, "frequency_hz": 1.0}, "trajectory.velocity_limit_m_s"),
    ({"kind": "point_to_point", "distance_m": 0.004, "move_time_s": 0.1}, "trajectory.velocity_limit_m_s"),
    ({"kind": "point_to_point", "distance_m": 0.001, "move_time_s": 0.05}, "trajectory.acceleration_limit_m_s2"),
])
def test_a_fast_reference_is_refused(tmp_path, traj, key):
    """Was: any amplitude and frequency ran (a ±1 m sine on arming)."""
    data = yaml.safe_load((CONFIGS / "rig.yaml").read_text())
    data["trajectory"] = traj
    with pytest.raises(ConfigError) as info:
        load_config(write(tmp_path, data))
    assert info.value.key_path == key


def test_window_constants_bound_the_shapes():
    u = [k * 5e-5 for k in range(100_001)]  # [0, 5]
    w1 = max(3 * x * x * math.exp(-x ** 3) for x in u)
    w2 = max(abs(6 * x - 9 * x ** 4) * math.exp(-x ** 3) for x in u)
    assert w1 <= tr._W1 <= 1.0001 * w1 and w2 <= tr._W2 <= 1.0001 * w2
    s = [tr._smoothstep(k * 1e-5) for k in range(100_001)]
    assert max(abs(v[1]) for v in s) <= tr._S1 and max(abs(v[2]) for v in s) <= tr._S2


# ----------------------------------------------------------------------------- arming at rest
class Sensors:
    """What Supervisor.evaluate reads of runtime.frames.SensorInput."""

    def __init__(self, velocity_m_s=0.0):
        self.position_m, self.velocity_m_s = 0.0, velocity_m_s
        self.p1_pa = self.p2_pa = 3e6
        self.position_rx_ns = self.pressure_rx_ns = 1

    def error_streak(self):
        return 0


def test_the_supervisor_arms_only_with_the_axis_at_rest():
    """Was: armed whatever the axis did (transients up to 13 mm after a reset)."""
    sup = Supervisor(SupervisorConfig(auto_enable=True, arm_after_valid_cycles=3, arm_velocity_max_m_s=0.005), 1e-3)
    moving = Sensors(velocity_m_s=0.05)
    for _ in range(20):
        assert not sup.evaluate(moving, True)
    assert sup.state == State.READY  # inputs valid, only the motion keeps it from arming
    assert sup.evaluate(Sensors(velocity_m_s=-0.004), True) and sup.just_armed


def test_re_arming_after_a_fault_waits_for_rest_and_has_no_transient(rig_cfg):
    """Lockstep: fault at 0.8 m/s, reset at once; the re-arm waits until the axis stopped.

    Before the fix it re-armed 9 cycles later at 0.80 m/s and the tracking
    error reached 17.7 mm in the next second (0.8 mm with the fix, 87 cycles
    after the reset at -1.5 mm/s)."""
    from runtime.sim.lockstep import LockstepRig, sim_supervisor_config

    sup_cfg = dataclasses.replace(sim_supervisor_config(rig_cfg), arm_after_valid_cycles=10)
    with LockstepRig(rig_cfg, "arcnn", 1, supervisor_cfg=sup_cfg) as rig:
        for _ in range(6000):
            rig.step()
        s = rig.node.sensors
        assert abs(s.velocity_m_s) > 0.5  # moving fast when the fault comes
        rig.supervisor.latch(Fault.TRACKING_ERROR)
        rig.supervisor.request_reset()
        armed_at, v_at_arm, e_max = None, None, 0.0
        for k in range(3000):
            rig.step()
            if armed_at is None and rig.supervisor.armed:
                armed_at, v_at_arm = k, s.velocity_m_s
            elif armed_at is not None and k - armed_at <= 1000:
                e_max = max(e_max, abs(rig.node.tracking_error_m))
    assert armed_at is not None, "never re-armed"
    assert abs(v_at_arm) <= sup_cfg.arm_velocity_max_m_s
    assert e_max < 2.5e-3, e_max

"""Steady-window honesty of `sim --json`: limit cycles and saturation are seen, clean runs are not flagged."""
import numpy as np
import pytest

from runtime.sim.steadiness import steady_window_checks

TS = 1e-3
T = np.arange(0.0, 20.0, TS)
STEADY = 10.0
RNG = np.random.default_rng(7)


def clean_run():
    """A healthy rig run: 10 µm error at the trajectory's 0.16 Hz, quantisation-size noise, 3 V command."""
    e = 1e-5 * np.sin(T) + 1e-6 * RNG.standard_normal(len(T))
    u = 3.0 * np.cos(T) + 0.05 * RNG.standard_normal(len(T))
    return e, u


def test_clean_run_is_not_a_limit_cycle():
    e, u = clean_run()
    m = steady_window_checks(T, e, u, TS, STEADY, 10.0)
    assert not m["limit_cycle"]
    assert m["steady_saturated_fraction"] == 0.0


def test_demanding_reference_saturating_at_its_own_pace_is_not_a_limit_cycle():
    """A reference that needs the full valve at its peaks saturates twice a period, not tens of times a second."""
    u = np.clip(12.0 * np.cos(T), -10.0, 10.0)
    e = 1e-5 * np.sin(T)
    m = steady_window_checks(T, e, u, TS, STEADY, 10.0)
    assert m["steady_saturated_fraction"] > 0.2
    assert not m["limit_cycle"]


def test_bang_bang_at_the_valve_limit_is_a_limit_cycle():
    """The issue's case: ±10 V at 45 Hz on top of the motion."""
    e, u = clean_run()
    u = np.clip(u + 12.0 * np.sign(np.sin(2 * np.pi * 45.0 * T)), -10.0, 10.0)
    m = steady_window_checks(T, e, u, TS, STEADY, 10.0)
    assert m["limit_cycle"]
    assert m["steady_saturated_fraction"] > 0.3
    assert m["saturation_entries_per_s"] > 40.0


@pytest.mark.parametrize("amplitude_v, expected", [(0.8, True), (0.1, False)])
def test_unsaturated_command_oscillation(amplitude_v, expected):
    """A sustained 48 Hz line in the command (the issue's ARC with spool and noise: 0.8 V) is a cycle; 0.1 V is not."""
    e, u = clean_run()
    u = u + amplitude_v * np.sin(2 * np.pi * 48.0 * T)
    m = steady_window_checks(T, e, u, TS, STEADY, 10.0)
    assert m["limit_cycle"] is expected
    if expected:
        assert m["oscillation_frequency_hz"] == pytest.approx(48.0, abs=0.5)


def test_oscillation_that_stops_halfway_is_not_sustained():
    e, u = clean_run()
    burst = np.where((T >= 10.0) & (T < 14.0), 2.0 * np.sin(2 * np.pi * 30.0 * T), 0.0)
    m = steady_window_checks(T, e, u + burst, TS, STEADY, 10.0)
    assert not m["limit_cycle"]


def ring(t_hit, f_hz, amplitude, decay_s):
    """A lightly damped mode excited once at ``t_hit``: what a PID's hydraulic mode does after a friction reversal."""
    after = np.clip(T - t_hit, 0.0, None)
    return np.where(T >= t_hit, amplitude * np.exp(-after / decay_s) * np.sin(2 * np.pi * f_hz * after), 0.0)


@pytest.mark.parametrize("signal", ["error", "command"])
def test_a_ring_that_dies_out_within_the_window_is_not_a_limit_cycle(signal):
    """Excited a quarter into the steady window, it shows in both halves at one frequency above
    the floor (which the halves alone called a cycle: `sim --controller pid --case 1
    --duration-s 4`, a 7 Hz ring of 128 then 83 µm on 1.6 mm of error, was `diverged`), and by
    the window's last quarter it has decayed below the floor."""
    e, u = clean_run()
    if signal == "error":  # 1 mm of tracking error: the floor is 5 % of it
        e = 1e-3 * np.sin(T) + 1e-6 * RNG.standard_normal(len(T)) + ring(12.5, 7.0, 4e-4, 3.0)
    else:  # the floor: 0.5 V (5 % of 10 V)
        u = u + ring(12.5, 7.0, 5.0, 2.5)
    m = steady_window_checks(T, e, u, TS, STEADY, 10.0)
    assert not m["limit_cycle"], m
    # both halves do show it above the floor: the old rule's verdict was a cycle
    floor = 0.05 * np.max(np.abs(e[T >= STEADY])) if signal == "error" else 0.5
    assert (m["oscillation_error_m"] if signal == "error" else m["oscillation_command_v"]) > floor


@pytest.mark.parametrize("envelope", ["growing", "following the trajectory", "fading but there"])
def test_a_line_still_there_at_the_end_is_a_limit_cycle(envelope):
    """An instability building up (the paper's ARC in its own loop: 0.02 → 3 V over its window),
    a cycle whose size follows the motion, one that weakens but lasts: all cycles."""
    e, u = clean_run()
    s = (T - STEADY) / (T[-1] - STEADY)
    # (above the 0.5 V floor at the end: a line that has faded below it by then is not judged a cycle)
    amp = {"growing": 0.3 + 3.0 * s * s, "following the trajectory": 1.5 + 0.9 * np.cos(0.5 * T),
           "fading but there": 3.0 - 2.0 * s}[envelope]
    m = steady_window_checks(T, e, u + amp * np.sin(2 * np.pi * 210.0 * T), TS, STEADY, 10.0)
    assert m["limit_cycle"], m
    assert m["oscillation_frequency_hz"] == pytest.approx(210.0, abs=0.5)


def _wander(seed: int, t):
    """A loop's noise-driven wander: white noise through a 2 Hz first-order low-pass."""
    w = np.random.default_rng(seed).standard_normal(len(t))
    a = np.exp(-2 * np.pi * 2.0 * TS)
    y = np.zeros_like(w)
    for i in range(1, len(w)):
        y[i] = a * y[i - 1] + (1 - a) * w[i]
    return y


@pytest.mark.parametrize("seed", [0, 5])
def test_wander_falling_through_the_bands_edge_is_not_a_line(seed):
    """A 2 s run judges lines from 6 Hz up; a spectrum still falling there has its largest bin at
    the edge, 10x above the band's median, in both halves: it was called a 6 Hz cycle (ARCNN and
    ARC of configs/robustness/sensor-noise.yaml and realistic-rig.yaml, 2 s runs, every case)."""
    t = np.arange(0.0, 2.0, TS)
    rng = np.random.default_rng(100 + seed)
    e = 1e-4 * np.sin(0.5 * t) + 2e-4 * _wander(seed, t) + 1e-7 * rng.standard_normal(len(t))
    u = 0.5 * np.cos(0.5 * t) + 0.01 * rng.standard_normal(len(t))
    m = steady_window_checks(t, e, u, TS, 1.0, 10.0)
    assert not m["limit_cycle"], m


def test_a_line_at_the_bands_first_bin_is_still_a_line():
    t = np.arange(0.0, 2.0, TS)
    rng = np.random.default_rng(11)
    e = 1e-4 * np.sin(0.5 * t) + 3e-5 * np.sin(2 * np.pi * 6.0 * t) + 1e-7 * rng.standard_normal(len(t))
    u = 0.5 * np.cos(0.5 * t) + 0.01 * rng.standard_normal(len(t))
    m = steady_window_checks(t, e, u, TS, 1.0, 10.0)
    assert m["limit_cycle"] and m["oscillation_frequency_hz"] == pytest.approx(6.0), m


def test_error_oscillation_well_above_noise():
    """A 6 Hz, 50 µm error oscillation with a quiet command (a low-frequency mode) is a cycle."""
    e, u = clean_run()
    m = steady_window_checks(T, e + 5e-5 * np.sin(2 * np.pi * 6.0 * T), u, TS, STEADY, 10.0)
    assert m["limit_cycle"]


def test_runaway_is_not_called_a_limit_cycle():
    e, u = clean_run()
    e[15000:] = np.inf
    m = steady_window_checks(T, e, u, TS, STEADY, 10.0)
    assert not m["limit_cycle"] and m["steady_saturated_fraction"] is None


def short(sim):
    import dataclasses

    return dataclasses.replace(sim, duration_s=6.0, steady_start_s=3.0)


def test_sim_metrics_report_a_limit_cycle_of_the_paper_pid_in_the_rig_loop(rig_cfg):
    """End to end: the paper's PID gains through the rig loop chatter at ±10 V (the issue's complaint)."""
    from conftest import replace_path
    from runtime.sim.runs import simulate

    cfg = replace_path(rig_cfg, "controllers.pid", replace_path(rig_cfg.controllers.pid, "kp", 200.0))
    cfg = replace_path(cfg, "controllers.pid.kd", 50.0)
    cfg = replace_path(cfg, "controllers.pid.velocity_feedforward_v_per_m_s", 0.0)
    cfg = replace_path(cfg, "sim", short(rig_cfg.sim))
    m = simulate(cfg, "pid", 1, "direct").metrics
    assert m["limit_cycle"] and m["diverged"] and not m["runaway"]
    rig = simulate(replace_path(rig_cfg, "sim", short(rig_cfg.sim)), "pid", 1, "direct").metrics
    assert not rig["limit_cycle"] and not rig["diverged"]

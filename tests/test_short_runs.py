"""Short runs (0.15-1 s): a healthy loop is not called diverged, a diverging one still is.

The steady window of a short run holds no period of the slow tracking error
(the trajectory's 0.16 Hz, the start-up), so that error is a trend across
each half.  Its Hann main lobe fills the first two bins above DC, which at
0.15 s (bins of 13.3 Hz) were above the 5 Hz band edge: the rig PID was
"limit cycling" at 13 Hz on a 0.3 s run (`arcnn-hil sim --controller pid
--case 1 --json --duration-s 0.3`).  The band now starts at 3 periods per
half (runtime/sim/steadiness.py); these tests hold both sides.
"""
import dataclasses
import json

import numpy as np
import pytest

from conftest import CONFIGS, replace_path
from runtime.config.tree import load_config
from runtime.sim.runs import simulate
from runtime.sim.steadiness import MIN_FREQUENCY_HZ, judged_min_frequency_hz, steady_window_checks

TS = 1e-3


def shortened(cfg, duration_s: float):
    """The run `--duration-s` makes of ``cfg``: the steady window is the second half."""
    return replace_path(cfg, "sim", dataclasses.replace(cfg.sim, duration_s=duration_s,
                                                        steady_start_s=duration_s / 2))


def metrics(cfg, controller, case, duration_s, transport="direct"):
    return simulate(shortened(cfg, duration_s), controller, case, transport).metrics


# -- the judged band -------------------------------------------------------------------------

@pytest.mark.parametrize("n", [1000, 1001, 1600, 4000, 10000, 100000])
def test_long_windows_judge_exactly_the_bins_they_judged_before(n):
    """Halves over 0.4 s: the scaled band holds the very bins of the 5 Hz band (fingerprint unchanged)."""
    f = np.fft.rfftfreq(n // 2, TS)
    assert np.array_equal(f >= judged_min_frequency_hz(n, TS), f >= MIN_FREQUENCY_HZ)


@pytest.mark.parametrize("window_s, lowest_hz", [(0.15, 40.0), (0.25, 24.0), (0.4, 15.0), (0.6, 10.0)])
def test_short_windows_judge_lines_of_three_periods_per_half(window_s, lowest_hz):
    n = int(round(window_s / TS))
    assert judged_min_frequency_hz(n, TS) == pytest.approx(lowest_hz, rel=1e-6)
    f = np.fft.rfftfreq(n // 2, TS)
    first = f[f >= judged_min_frequency_hz(n, TS)][0]
    assert first * (n // 2) * TS == pytest.approx(3.0)  # the third bin above DC, not the first


# -- synthetic steady windows ----------------------------------------------------------------

def window(duration_s):
    t = np.arange(0.0, duration_s, TS)
    return t, duration_s / 2


def startup_error(t):
    """A healthy start-up: tens of µm of slow error (a trend and a curve over a short window)."""
    return 5e-4 * t * t + 2e-5 * np.sin(2 * np.pi * 0.16 * t) + 2e-7 * np.random.default_rng(3).standard_normal(len(t))


@pytest.mark.parametrize("duration_s", [0.2, 0.3, 0.5, 0.8, 1.2])
def test_slow_error_of_a_short_window_is_not_a_line(duration_s):
    t, steady = window(duration_s)
    e = startup_error(t)
    u = 0.01 * t
    m = steady_window_checks(t, e, u, TS, steady, 10.0)
    assert not m["limit_cycle"], m
    assert m["oscillation_frequency_hz"] is None


@pytest.mark.parametrize("duration_s, f_hz", [(0.2, 120.0), (0.2, 272.0), (0.3, 120.0), (0.3, 60.0),
                                              (0.5, 48.0), (1.0, 20.0)])
def test_a_fast_line_of_a_short_window_is_still_a_limit_cycle(duration_s, f_hz):
    """The paper's ARCNN's ~120-270 Hz command lines, and slower ones a longer window resolves."""
    t, steady = window(duration_s)
    e = startup_error(t)
    u = 0.01 * t + 2.0 * np.sin(2 * np.pi * f_hz * t)
    m = steady_window_checks(t, e, u, TS, steady, 10.0)
    assert m["limit_cycle"], m
    bin_hz = 1.0 / (int(round(duration_s / 2 / TS)) // 2 * TS)  # the halves' resolution
    assert m["oscillation_frequency_hz"] == pytest.approx(f_hz, abs=bin_hz)


@pytest.mark.parametrize("duration_s", [0.15, 0.3, 1.0])
def test_bang_bang_in_a_short_window_is_still_a_limit_cycle(duration_s):
    t, steady = window(duration_s)
    u = np.clip(12.0 * np.sign(np.sin(2 * np.pi * 45.0 * t)), -10.0, 10.0)
    m = steady_window_checks(t, startup_error(t), u, TS, steady, 10.0)
    assert m["limit_cycle"] and m["steady_saturated_fraction"] > 0.9


# -- closed loop: healthy short runs are not diverged -----------------------------------------

@pytest.mark.parametrize("duration_s", [0.3, 0.4, 0.5, 0.8])
@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_the_rig_pid_is_not_diverged_on_a_short_run(rig_cfg, duration_s, case):
    m = metrics(rig_cfg, "pid", case, duration_s)
    assert not m["diverged"] and not m["limit_cycle"] and not m["runaway"], m


@pytest.mark.parametrize("duration_s", [0.3, 0.5])
@pytest.mark.parametrize("controller", ["arcnn", "arc"])
def test_stiff_arc_and_arcnn_are_not_diverged_on_a_short_run(rig_cfg, controller, duration_s):
    """k3 = 1e5 (400× the rig's): its slow start-up error was a 13 / 8 Hz "line"; it settles (1 s: no cycle)."""
    cfg = replace_path(rig_cfg, "controllers.arcnn.k3", 1e5)
    for case in (1, 3):
        m = metrics(cfg, controller, case, duration_s)
        assert not m["diverged"] and not m["limit_cycle"], m


@pytest.mark.parametrize("controller", ["arcnn", "arc", "pid"])
def test_the_rig_controllers_are_not_diverged_on_short_bus_runs(rig_cfg, controller):
    for duration_s in (0.2, 0.3, 0.5):
        m = metrics(rig_cfg, controller, 2, duration_s, "bus")
        assert not m["diverged"], (duration_s, m)


def test_sim_cli_short_pid_run_is_not_diverged(capsys):
    """The command that showed the defect."""
    from runtime.cli import main

    rc = main(["sim", "--controller", "pid", "--case", "1", "--json", "--quiet", "--no-report",
               "--duration-s", "0.3"])
    assert rc == 0
    (m,) = json.loads(capsys.readouterr().out)
    assert m["diverged"] is False and m["limit_cycle"] is False


@pytest.mark.parametrize("case", [1, 3])
def test_sim_cli_4_s_pid_run_with_a_dying_ring_is_not_diverged(capsys, case):
    """The command that showed the defect: a 7 Hz ring excited in the [2, 4] s window, 128 then
    83 µm in its halves and dying, was judged a limit cycle (and the run `diverged`)."""
    from runtime.cli import main

    rc = main(["sim", "--controller", "pid", "--case", str(case), "--json", "--quiet", "--no-report",
               "--duration-s", "4"])
    assert rc == 0
    (m,) = json.loads(capsys.readouterr().out)
    assert m["diverged"] is False and m["limit_cycle"] is False, m
    assert m["oscillation_error_m"] > 5e-5  # the ring is there and measured, only not a cycle


# -- closed loop: genuinely diverging short runs still are ------------------------------------

@pytest.mark.parametrize("kp, duration_s", [(1e5, 0.15), (1e5, 0.2), (1e5, 0.3), (1e4, 0.5), (1e4, 0.8),
                                            (1e3, 1.0), (1e3, 1.5)])
def test_absurd_pid_gains_are_diverged_on_a_short_run(rig_cfg, kp, duration_s):
    """Gains that bang the valve between its limits within the run (the paper's PID gains were 200)."""
    cfg = replace_path(rig_cfg, "controllers.pid.kp", kp)
    for case in (1, 2):
        m = metrics(cfg, "pid", case, duration_s)
        assert m["diverged"] and m["limit_cycle"] and m["max_abs_command_v"] == pytest.approx(10.0), m


@pytest.mark.parametrize("controller, duration_s", [("arcnn", 0.15), ("arcnn", 0.2), ("arcnn", 0.3), ("arcnn", 0.5),
                                                    ("arcnn", 0.8), ("arc", 0.15), ("arc", 0.2), ("arc", 0.3)])
def test_the_paper_controllers_in_the_rig_loop_are_diverged_on_a_short_run(rig_cfg, paper_cfg, controller,
                                                                             duration_s):
    """The paper's ARCNN / ARC through the rig loop: a 120-170 Hz command oscillation (148 V / 21 V)
    from the start.  (Its ARC's line drifts from 170 to 125 Hz between 0.2 and 0.8 s and is not
    sustained over those windows; from 1 s on it is.)"""
    cfg = replace_path(rig_cfg, "controllers", paper_cfg.controllers)
    cfg = replace_path(cfg, "plant.valve_input_limit_v", 0.0)
    for case in (1, 3):
        m = metrics(cfg, controller, case, duration_s)
        assert m["diverged"] and m["limit_cycle"] and not m["runaway"], m
        assert m["oscillation_frequency_hz"] > 90.0


@pytest.mark.parametrize("duration_s", [0.1, 0.2, 0.3])
def test_a_runaway_within_a_short_run_is_diverged(duration_s):
    """No valve limit and kp = 1e6: the command passes sim.divergence_command_v within 0.1 s."""
    cfg = load_config(CONFIGS / "emulated-rig.yaml",
                      ["controllers.valve_unlimited=true", "controllers.pid.valve_limit_v=0",
                       "plant.valve_input_limit_v=0", "controllers.pid.kp=1e6"])
    for case in (1, 4):
        m = metrics(cfg, "pid", case, duration_s)
        assert m["diverged"] and m["runaway"], m

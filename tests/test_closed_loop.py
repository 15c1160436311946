"""Closed-loop regression bounds and acceptance figures of the control core.

Fast: direct runs (the same objects as over the bus, without frames) of
14 s with the steady window from 7 s; measured figures (`arcnn-hil sim
--direct --duration-s 14 --json`) are in the comments, bounds are about 2×.
The over-the-bus acceptance is the `slow` test at the end.
"""
import dataclasses

import pytest

from runtime.sim.runs import run_many, simulate

from conftest import replace_path

PAPER_ARCNN = {1: 2.6e-4, 2: 3e-4, 3: 5e-4, 4: 1e-3}
QUARTER_PAPER = {case: e / 4 for case, e in PAPER_ARCNN.items()}  # the acceptance

# About 2× the measured steady maximum error (m), 14 s runs.
REGRESSION_BOUND_M = {
    ("arcnn", 1): 4.5e-6, ("arcnn", 2): 4.5e-6, ("arcnn", 3): 1.8e-5, ("arcnn", 4): 1.8e-5,  # 2.2e-6 2.2e-6 8.9e-6 8.9e-6
    ("arc", 1): 5.0e-6, ("arc", 2): 5.0e-6, ("arc", 3): 7.0e-5, ("arc", 4): 7.0e-5,  # 2.4e-6 2.4e-6 3.6e-5 3.6e-5
    ("pid", 1): 8.6e-3, ("pid", 2): 0.17, ("pid", 3): 2.0e-2, ("pid", 4): 0.18,  # 4.3e-3 8.7e-2 1.0e-2 9.0e-2
}


def short(cfg, duration_s=14.0, steady_s=7.0):
    return replace_path(cfg, "sim", dataclasses.replace(cfg.sim, duration_s=duration_s, steady_start_s=steady_s))


@pytest.fixture(scope="module")
def rig_table(rig_cfg):
    runs = [(c, k) for c in ("arcnn", "arc", "pid") for k in (1, 2, 3, 4)]
    results = run_many(short(rig_cfg), runs, "direct", 2)
    return {(r.controller, r.case): r.metrics for r in results}


@pytest.mark.parametrize("key", sorted(REGRESSION_BOUND_M))
def test_regression_bounds(rig_table, key):
    m = rig_table[key]
    assert not m["diverged"]  # neither a runaway nor a limit cycle
    assert m["steady_saturated_fraction"] == 0.0
    assert m["steady_max_error_m"] <= REGRESSION_BOUND_M[key]


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_rig_arcnn_meets_a_quarter_of_the_paper(rig_table, case):
    assert rig_table[("arcnn", case)]["steady_max_error_m"] <= QUARTER_PAPER[case]


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_network_never_makes_it_worse_and_earns_its_place(rig_table, case):
    """ARCNN ≤ 1.1 × ARC in every case, ≤ ARC in case 2 (a valve-gain error the network must leave
    to θ̂5), and clearly better where the disturbance depends on the state (cases 3, 4)."""
    arcnn = rig_table[("arcnn", case)]["steady_max_error_m"]
    arc = rig_table[("arc", case)]["steady_max_error_m"]
    assert arcnn <= 1.1 * arc
    if case == 2:
        assert arcnn <= arc
    if case in (3, 4):
        assert arc / arcnn > 2.5  # measured 4.0


@pytest.mark.parametrize("case, paper", [(1, 1.353e-2), (2, 2.697e-2)])
def test_paper_config_pid_reproduces_paper(paper_cfg, case, paper):
    m = simulate(paper_cfg, "pid", case).metrics
    assert m["steady_max_error_m"] == pytest.approx(paper, rel=0.01)


def test_paper_arcnn_is_unusable_in_the_rig_loop(paper_cfg, rig_cfg):
    """Spec §5: the paper's ARCNN, as printed, cannot run the loop a CAN rig closes.

    Through this loop (1 kHz, one cycle of delay, quantised sensors, no valve
    limit) it oscillates with commands of ±150 V and errors near 2 mm.
    """
    cfg = replace_path(short(rig_cfg), "controllers", paper_cfg.controllers)
    cfg = replace_path(cfg, "plant.valve_input_limit_v", 0.0)
    m = simulate(cfg, "arcnn", 1, "direct").metrics
    assert m["diverged"]
    assert m["steady_max_error_m"] > 5 * 2.6e-4


SPOOL40 = {"spool_order": "second", "spool_bandwidth_hz": 40.0, "spool_damping": 0.7}
NOISE = {"position_noise_m": 2e-6, "velocity_noise_m_s": 1e-4, "pressure_noise_pa": 5e4}


def _variant(cfg, plant=None, model=None, sensors=None):
    if plant:
        cfg = replace_path(cfg, "plant", dataclasses.replace(cfg.plant, **plant))
    if model:
        cfg = replace_path(cfg, "model", dataclasses.replace(cfg.model, **model))
    if sensors:
        cfg = replace_path(cfg, "sensors", dataclasses.replace(cfg.sensors, **sensors))
    return cfg


@pytest.mark.parametrize("variant", ["spool40_told", "spool80_noise_told", "noise"])
@pytest.mark.parametrize("case", [1, 3])
def test_no_limit_cycle_with_a_slow_spool_or_sensor_noise(rig_cfg, variant, case):
    """The issue's failures: a 70-80 Hz spool (with noise) made ARCNN bang the valve at ±10 V."""
    cfg = short(rig_cfg, 10.0, 5.0)
    if variant == "spool40_told":
        cfg = _variant(cfg, plant=SPOOL40, model=SPOOL40)
    elif variant == "spool80_noise_told":
        sp = {**SPOOL40, "spool_bandwidth_hz": 80.0}
        cfg = _variant(cfg, plant=sp, model=sp, sensors=NOISE)
    else:
        cfg = _variant(cfg, sensors=NOISE)
    m = simulate(cfg, "arcnn", case, "direct").metrics
    assert not m["limit_cycle"] and not m["runaway"]
    assert m["steady_saturated_fraction"] == 0.0
    assert m["oscillation_command_v"] < 0.5  # no line in the command near the cycle's size
    assert m["steady_max_error_m"] <= PAPER_ARCNN[case]


@pytest.mark.parametrize("told, true", [(0, 1), (2, 1)])
def test_latency_told_wrong_by_one_cycle_is_tolerated(rig_cfg, told, true):
    """Sensor latency off by one cycle either way: stable and bounded (the error is then ~v·Ts, 1 mm)."""
    cfg = _variant(short(rig_cfg, 10.0, 5.0), sensors={"latency_samples": true}, model={"sensor_latency_cycles": told})
    m = simulate(cfg, "arcnn", 3, "direct").metrics
    assert not m["diverged"]
    assert m["steady_max_error_m"] < 2e-3


def test_told_latency_is_compensated(rig_cfg):
    """Told, the same latency costs almost nothing (untold it costs ~1 mm, test above)."""
    cfg = _variant(short(rig_cfg, 10.0, 5.0), sensors={"latency_samples": 1}, model={"sensor_latency_cycles": 1})
    m = simulate(cfg, "arcnn", 1, "direct").metrics
    assert m["steady_max_error_m"] <= QUARTER_PAPER[1]


@pytest.mark.slow
def test_over_the_bus_nominal_acceptance(rig_cfg):
    """`arcnn-hil sim` (over the bus): ARCNN ≤ ¼ of the paper in every case and ≤ ARC in case 2.

    Measured 2.25e-6 / 2.20e-6 / 8.82e-6 / 8.85e-6 m (ARC 2.38e-6 / 2.34e-6 / 3.57e-5 / 3.57e-5).
    """
    runs = [(c, k) for c in ("arcnn", "arc") for k in (1, 2, 3, 4)]
    table = {(r.controller, r.case): r.metrics for r in run_many(rig_cfg, runs, "bus", 2)}
    for case in (1, 2, 3, 4):
        m = table[("arcnn", case)]
        assert not m["diverged"] and m["steady_max_error_m"] <= QUARTER_PAPER[case]
    assert table[("arcnn", 2)]["steady_max_error_m"] <= table[("arc", 2)]["steady_max_error_m"]


@pytest.mark.slow
def test_paper_faithful_arcnn_case1_error_at_or_below_paper_and_its_oscillation_is_seen(paper_cfg):
    """configs/paper.yaml reaches the paper's case-1 figure; the honest metrics also see the
    ~270 Hz, tens-of-volts oscillation of the paper's ARCNN in its own idealised loop."""
    m = simulate(paper_cfg, "arcnn", 1).metrics
    assert m["steady_max_error_m"] <= 2.6e-4
    assert m["limit_cycle"] and not m["runaway"]

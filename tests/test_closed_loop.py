"""Closed-loop regression bounds: the acceptance figures of the control core."""
import pytest

from runtime.sim.runs import simulate

from conftest import replace_path

# A quarter of the paper's ARCNN figures (the acceptance), metres.
ARCNN_BOUND = {1: 6.5e-5, 2: 7.5e-5, 3: 1.25e-4, 4: 2.5e-4}


@pytest.fixture(scope="module")
def rig_table(rig_cfg):
    return {(c, k): simulate(rig_cfg, c, k, "direct").metrics for c in ("arcnn", "arc", "pid") for k in (1, 2, 3, 4)}


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_rig_arcnn_meets_a_quarter_of_the_paper(rig_table, case):
    m = rig_table[("arcnn", case)]
    assert not m["diverged"]
    assert m["steady_max_error_m"] <= ARCNN_BOUND[case]
    assert m["max_abs_command_v"] <= 10.0 + 1e-9


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_adaptive_controllers_far_below_pid(rig_table, case):
    pid = rig_table[("pid", case)]["steady_max_error_m"]
    for c in ("arcnn", "arc"):
        assert not rig_table[(c, case)]["diverged"]
        assert rig_table[(c, case)]["steady_max_error_m"] * 20 < pid


@pytest.mark.parametrize("case", [3, 4])
def test_network_earns_its_place_in_state_dependent_cases(rig_table, case):
    ratio = rig_table[("arc", case)]["steady_max_error_m"] / rig_table[("arcnn", case)]["steady_max_error_m"]
    assert ratio > 2.0


@pytest.mark.parametrize("case, paper", [(1, 1.3e-2), (2, 2.6e-2)])
def test_paper_config_pid_reproduces_paper(paper_cfg, case, paper):
    m = simulate(paper_cfg, "pid", case).metrics
    assert m["steady_max_error_m"] == pytest.approx(paper, rel=0.15)


def test_paper_faithful_arcnn_case1_at_or_below_paper(paper_cfg):
    m = simulate(paper_cfg, "arcnn", 1).metrics
    assert not m["diverged"]
    assert m["steady_max_error_m"] <= 2.6e-4


def test_paper_arcnn_is_unusable_in_the_rig_loop(paper_cfg, rig_cfg):
    """Spec §5: the paper's ARCNN, as printed, cannot run the loop a CAN rig closes.

    Through this loop (1 kHz, one cycle of delay, quantised sensors, no valve
    limit) it does not run away to kV as the spec's reference did, but it
    oscillates with commands of ±150 V and errors near 2 mm.
    """
    cfg = replace_path(rig_cfg, "controllers", paper_cfg.controllers)
    cfg = replace_path(cfg, "plant.valve_input_limit_v", 0.0)
    m = simulate(cfg, "arcnn", 1, "direct").metrics
    assert m["diverged"] or (m["steady_max_error_m"] > 5 * 2.6e-4 and m["max_abs_command_v"] > 100.0)


@pytest.mark.parametrize("variant", ["delay_doubled", "velocity_from_position", "both"])
@pytest.mark.parametrize("case", [1, 3, 4])
def test_rig_design_degrades_gracefully(rig_cfg, variant, case):
    cfg = rig_cfg
    if variant in ("delay_doubled", "both"):
        cfg = replace_path(cfg, "loop.command_delay_cycles", 2)
    if variant in ("velocity_from_position", "both"):
        cfg = replace_path(cfg, "controllers.velocity.source", "position")
    r = simulate(cfg, "arcnn", case, "direct")
    m = r.metrics
    assert not m["diverged"]
    assert m["max_abs_command_v"] < 10.0  # no saturating limit cycle
    assert m["steady_max_error_m"] <= 2 * ARCNN_BOUND[case]
    t, e = r.column("t"), abs(r.column("error_m"))
    # No growing oscillation: the last 5 s are no worse than the 5 s before.
    assert e[t >= 15.0].max() <= 1.5 * e[(t >= 10.0) & (t < 15.0)].max()

import dataclasses
import math

import pytest

from plant_emulator.model import HydraulicAxis, PlantParams
from runtime.control.arcnn import ArcnnConfig, ArcnnController
from runtime.control.model import NominalModel
from runtime.control.network import NetworkConfig
from runtime.control.pid import PidConfig, PidController
from runtime.control.registry import make_controller
from runtime.control.trajectories import PaperSine, Reference

from conftest import replace_path

FROZEN = dict(gamma=(0.0, 0.0, 0.0, 0.0), theta_init=(72.0, 6.0, 3.0, 6e-12))
NETWORKS = {
    "paper": NetworkConfig(channel="force", centres=((-0.8, -0.8), (-0.4, -0.4), (0.0, 0.0), (0.4, 0.4), (0.8, 0.8)),
                           width=5.0, gain=0.0, initial_weight=10.0),
    "grid": NetworkConfig(channel="force", grid=((-1.0, 0.0, 1.0), (-1.0, 0.0, 1.0)), width=0.6, gain=0.0,
                          initial_weight=3.0, input_scale=(0.8, 1.3)),
}


def frozen_controller(net):
    cfg = ArcnnConfig(network=net, **FROZEN)
    c = ArcnnController(cfg, NominalModel(), Reference(PaperSine()), 1e-4)
    for j in range(len(c.w_hat)):
        c.w_hat[j] = 3.0 + 2.0 * math.sin(j)  # weights that make ∂(Wᵀh)/∂x non-trivial
    return c


def alpha2_at(c, t, x1, x2):
    c.step(t, x1, x2, 4.1e6, 2.9e6)
    return c.alpha2


@pytest.mark.parametrize("net", sorted(NETWORKS))
@pytest.mark.parametrize("t, x1, x2", [(3.3, 0.21, 0.37), (11.2, -0.6, -0.45), (7.0, 0.9, 0.05)])
def test_alpha2_partial_derivatives_match_finite_differences(net, t, x1, x2):
    c = frozen_controller(NETWORKS[net])
    c.step(t, x1, x2, 4.1e6, 2.9e6)
    da_dt, da_dx1, da_dx2 = c.da_dt, c.da_dx1, c.da_dx2
    h = 1e-6
    fd_t = (alpha2_at(c, t + h, x1, x2) - alpha2_at(c, t - h, x1, x2)) / (2 * h)
    fd_x1 = (alpha2_at(c, t, x1 + h, x2) - alpha2_at(c, t, x1 - h, x2)) / (2 * h)
    fd_x2 = (alpha2_at(c, t, x1, x2 + h) - alpha2_at(c, t, x1, x2 - h)) / (2 * h)
    assert da_dt == pytest.approx(fd_t, rel=1e-5, abs=1e-3)
    assert da_dx1 == pytest.approx(fd_x1, rel=1e-5, abs=1e-3)
    assert da_dx2 == pytest.approx(fd_x2, rel=1e-5, abs=1e-3)


def test_alpha2_partials_in_estimates_are_regressors():
    """∂α2/∂θ̂ = [x2, Sf(x2), 1, 0] and ∂α2/∂Ŵ = h(x) (spec §4)."""
    c = frozen_controller(NETWORKS["grid"])
    t, x1, x2 = 5.0, 0.3, 0.2
    base = alpha2_at(c, t, x1, x2)
    sf = 2 / math.pi * math.atan(1000 * x2)
    for i, expected in enumerate([x2, sf, 1.0, 0.0]):
        c.theta_hat[i] += 1.0
        assert alpha2_at(c, t, x1, x2) - base == pytest.approx(expected, abs=1e-9)
        c.theta_hat[i] -= 1.0
    h = list(c.net.h)
    for j in (0, 4, 8):
        c.w_hat[j] += 1.0
        assert alpha2_at(c, t, x1, x2) - base == pytest.approx(h[j], abs=1e-9)
        c.w_hat[j] -= 1.0


def _assert_within_bounds(c):
    cfg = c.cfg
    for i in range(4):
        assert cfg.theta_min[i] <= c.theta_hat[i] <= cfg.theta_max[i], (i, c.theta_hat[i])
    for w in c.w_hat:
        assert cfg.network.weight_min <= w <= cfg.network.weight_max
    assert cfg.valve_gain_min <= c.valve_gain_hat <= cfg.valve_gain_max


@pytest.mark.parametrize("config_name", ["paper_direct", "rig_indirect"])
def test_projection_keeps_every_estimate_in_bounds(config_name, paper_cfg, rig_cfg):
    """Even a loop that runs away (huge rates, wild measurements) never leaves the bounds."""
    if config_name == "paper_direct":
        arcnn = dataclasses.replace(paper_cfg.controllers.arcnn, gamma=(5e4, 2e4, 5e3, 1e-6),
                                    network=dataclasses.replace(paper_cfg.controllers.arcnn.network, gain=1e5),
                                    valve_gain_adaptation=True, valve_gain_gamma=1.0)
    else:
        arcnn = dataclasses.replace(rig_cfg.controllers.arcnn, estimator_force_gain=(1e6, 1e6, 1e6),
                                    estimator_valve_gain_p0=1e4, estimator_leakage_p0=1e4,
                                    estimator_network_gain=1e5)
    c = ArcnnController(arcnn, NominalModel(), Reference(PaperSine()), 1e-3, 1)
    hit_bound = False
    for k in range(3000):
        t = k * 1e-3
        x1 = 0.9 * math.sin(3 * t) + 0.05 * math.sin(97 * t)
        x2 = 2.7 * math.cos(3 * t) + 4.0 * math.cos(97 * t)
        p1 = 3.5e6 + 3.0e6 * math.sin(41 * t)
        p2 = 3.5e6 - 3.0e6 * math.sin(53 * t)
        c.step(t, x1, x2, p1, p2)
        _assert_within_bounds(c)
        hit_bound |= c.theta_hat[0] in (arcnn.theta_min[0], arcnn.theta_max[0])
    assert hit_bound  # the test drove the estimates onto a bound, so projection was exercised


def test_arc_error_energy_decays_with_exact_parameters():
    """Theorem 1 without uncertainty: V3 = ½k1²z1² + ½m z2² + ½z3² decays to zero."""
    plant_p = PlantParams(initial_position_m=0.005)
    model = NominalModel()
    cfg = ArcnnConfig(k1=100.0, k2=80.0, k3=50.0, gamma=(0.0,) * 4, theta_init=(80.0, 10.0, 0.0, 7e-12))
    ts = 1e-4
    c = ArcnnController(cfg, model, Reference(PaperSine()), ts)
    c.reset(0.0, 0.0)  # reference starts at 0: a 5 mm initial error
    axis = HydraulicAxis(plant_p)
    v3 = []
    for k in range(int(3.0 / ts)):
        u = c.step(k * ts, axis.y, axis.v, axis.p1, axis.p2)
        v3.append(0.5 * cfg.k1 ** 2 * c.z1 ** 2 + 0.5 * model.mass_kg * c.z2 ** 2 + 0.5 * c.z3 ** 2)
        axis.step(u, ts)
    assert v3[0] > 1.0
    # Decreasing over every 10 ms block while above the numerical floor ...
    blocks = [b for b in v3[::100] if b > 1e-3 * v3[0]]
    assert len(blocks) > 30
    assert all(b1 <= b0 * 1.0001 for b0, b1 in zip(blocks, blocks[1:]))
    # ... at least as fast as exp(-λt), λ = 2·min(k1, k2/m, k3) = 4 1/s, after the fast modes.
    lam = 2.0 * min(cfg.k1, cfg.k2 / model.mass_kg, cfg.k3)
    t0 = 500  # 50 ms
    for k in range(t0, len(v3), 1000):
        assert v3[k] <= v3[t0] * math.exp(-0.9 * lam * (k - t0) * ts)
    assert v3[-1] < 1e-4 * v3[0]


def test_indirect_estimator_identifies_true_parameters(rig_cfg):
    """The rig estimator converges on B, Af, dn and the valve gain of case 2 (0.5)."""
    from runtime.sim.runs import simulate

    cfg = replace_path(rig_cfg, "controllers.arc_from_arcnn", True)
    r = simulate(cfg, "arc", 2, "direct")
    assert r.column("theta1")[-1] == pytest.approx(80.0, rel=0.02)
    assert r.column("theta2")[-1] == pytest.approx(10.0, rel=0.05)
    assert abs(r.column("theta3")[-1]) < 0.5
    assert r.column("valve_gain_hat")[-1] == pytest.approx(0.5, rel=0.03)


def test_pid_is_the_papers_law():
    c = PidController(PidConfig(kp=200.0, ki=0.0, kd=50.0), Reference(PaperSine()), 1e-3)
    yd, yd1, _, _ = PaperSine().eval(4.0)
    u = c.step(4.0, 0.1, 0.2, 0.0, 0.0)
    assert u == pytest.approx(200.0 * (yd - 0.1) + 50.0 * (yd1 - 0.2))


def test_command_respects_valve_limit(rig_cfg):
    c = make_controller(rig_cfg, "arcnn")
    u = c.step(1.0, -0.5, 0.0, 3.5e6, 3.5e6)  # 0.5 m behind the reference
    assert abs(u) <= rig_cfg.controllers.arcnn.valve_limit_v
    assert c.saturated

"""Controller maths: derivatives, estimators, the valve twin, loop shaping, configuration rules."""
import dataclasses
import math

import pytest

from plant_emulator.model import HydraulicAxis, PlantParams
from runtime.control.arcnn import ArcnnConfig, ArcnnController, DirectAdaptation
from runtime.control.estimation import RegularisedLeastSquares
from runtime.control.model import NominalModel
from runtime.control.network import NetworkConfig
from runtime.control.pid import PidConfig, PidController
from runtime.control.registry import make_controller
from runtime.control.shaping import loop_gain_scale
from runtime.control.trajectories import PaperSine, Reference
from runtime.control.valve import SpoolModel
from runtime.errors import ConfigError

from conftest import replace_path

FROZEN = dict(direct=DirectAdaptation(gamma=(0.0, 0.0, 0.0, 0.0), network_gain=0.0),
              theta_init=(72.0, 6.0, 3.0, 6e-12))
NETWORKS = {
    "paper": NetworkConfig(channel="force", centres=((-0.8, -0.8), (-0.4, -0.4), (0.0, 0.0), (0.4, 0.4), (0.8, 0.8)),
                           width=5.0, initial_weight=10.0),
    "grid": NetworkConfig(channel="force", grid=((-1.0, 0.0, 1.0), (-1.0, 0.0, 1.0)), width=0.6,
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


def test_rig_law_uses_the_estimated_mass(rig_cfg):
    """α2 = m̂·ẋ2eq + θ̂1·x2 + θ̂2·Sf + θ̂3 − k2·z2 with this sample's estimates (mass included)."""
    c = make_controller(replace_path(rig_cfg, "controllers.arcnn.indirect.pressure_observer_gain", 1.0), "arc")
    samples = [(k * 1e-3, 0.2 * math.sin(k * 1e-3), 0.2 * math.cos(k * 1e-3), 3.6e6 + 3e4 * math.sin(0.03 * k),
                3.4e6) for k in range(2000)]
    for s in samples:
        c.step(*s)
    t, x1, x2, _, _ = samples[-1]
    yd, yd1, yd2, _ = c.reference.eval(t)
    z1 = x1 - yd
    z2 = x2 - yd1 + c.k1 * z1
    x2eq_dot = yd2 - c.k1 * (x2 - yd1)
    th1, th2, th3, _ = c.theta_hat
    sf = 2 / math.pi * math.atan(1000 * x2)
    assert c.mass_hat != pytest.approx(rig_cfg.model.mass_kg, rel=1e-3)  # the data moved it
    assert c.alpha2 == pytest.approx(c.mass_hat * x2eq_dot + th1 * x2 + th2 * sf + th3 - c.k2 * z2, rel=1e-12)


def test_arc_error_energy_decays_with_exact_parameters():
    """Theorem 1 without uncertainty: V3 = ½k1²z1² + ½m z2² + ½z3² decays to zero."""
    plant_p = PlantParams(initial_position_m=0.005)
    model = NominalModel()
    cfg = ArcnnConfig(k1=100.0, k2=80.0, k3=50.0, direct=DirectAdaptation(gamma=(0.0,) * 4),
                      theta_init=(80.0, 10.0, 0.0, 7e-12))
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
    blocks = [b for b in v3[::100] if b > 1e-3 * v3[0]]
    assert len(blocks) > 30
    assert all(b1 <= b0 * 1.0001 for b0, b1 in zip(blocks, blocks[1:]))
    lam = 2.0 * min(cfg.k1, cfg.k2 / model.mass_kg, cfg.k3)
    t0 = 500  # 50 ms
    for k in range(t0, len(v3), 1000):
        assert v3[k] <= v3[t0] * math.exp(-0.9 * lam * (k - t0) * ts)
    assert v3[-1] < 1e-4 * v3[0]


# --- the rig estimator ---------------------------------------------------------------------------

def _short(cfg, duration_s=14.0, steady_s=7.0):
    return replace_path(cfg, "sim", dataclasses.replace(cfg.sim, duration_s=duration_s, steady_start_s=steady_s))


@pytest.mark.parametrize("mass_kg, b, af", [(60.0, 240.0, 20.0), (26.0, 20.0, 40.0)])
def test_mass_and_friction_identified_within_10_percent(rig_cfg, mass_kg, b, af):
    """On the paper's sine (acceleration and velocity in quadrature: exciting), the rig ARC
    identifies a mass 50 % heavier or 35 % lighter than its model and friction far from its prior."""
    from runtime.sim.runs import simulate

    cfg = _short(rig_cfg)
    for key, value in (("mass_kg", mass_kg), ("viscous_damping_n_s_m", b), ("coulomb_friction_n", af)):
        cfg = replace_path(cfg, f"plant.{key}", value)
    r = simulate(cfg, "arc", 1, "direct")
    assert r.column("mass_hat")[-1] == pytest.approx(mass_kg, rel=0.10)
    assert r.column("theta1")[-1] == pytest.approx(b, rel=0.10)
    assert r.column("theta2")[-1] == pytest.approx(af, rel=0.10)
    assert r.metrics["steady_max_error_m"] < 2.6e-4


def test_valve_gain_of_case_2_identified(rig_cfg):
    from runtime.sim.runs import simulate

    r = simulate(_short(rig_cfg), "arc", 2, "direct")
    assert r.column("valve_gain_hat")[-1] == pytest.approx(0.5, rel=0.03)
    assert abs(r.column("theta3")[-1]) < 1.0


def _rls(p0=(100.0, 100.0), theta0=(0.0, 0.0), lo=(-10.0, -10.0), hi=(10.0, 10.0), memory_samples=5000):
    return RegularisedLeastSquares(p0, theta0, lo, hi, 1.0 - 1.0 / memory_samples)


def test_least_squares_no_drift_when_unexcited():
    """Excited, then 20 s (20 000 samples) where only the second regressor moves, with noise
    on y: the first estimate keeps its value instead of wandering with the noise."""
    import random

    rng = random.Random(3)
    est = _rls()
    for k in range(5000):
        phi = (math.sin(0.01 * k), math.cos(0.013 * k))
        est.update(phi, 3.0 * phi[0] - 2.0 * phi[1])
    assert est.theta[0] == pytest.approx(3.0, rel=1e-4)  # the weak prior costs a trace
    assert est.excitation > 100.0
    for k in range(20000):
        phi = (0.0, 1.0)
        est.update(phi, -2.0 + 0.1 * rng.gauss(0.0, 1.0))
    assert est.theta[0] == pytest.approx(3.0, rel=0.05)
    assert est.theta[1] == pytest.approx(-2.0, abs=0.05)


def test_least_squares_unexcited_direction_relaxes_to_the_prior_not_to_a_bound():
    """Long without excitation, an estimate returns to its prior (θ0 = 1), never runs to a bound."""
    est = _rls(theta0=(1.0, 0.0))
    for k in range(3000):
        phi = (math.sin(0.01 * k), 1.0)
        est.update(phi, 8.0 * phi[0])
    assert est.theta[0] == pytest.approx(8.0, abs=1e-3)
    for k in range(200_000):  # 40 memories
        est.update((0.0, 1.0), 0.0)
    assert est.theta[0] == pytest.approx(1.0, abs=0.5)


def test_least_squares_leaves_a_bound_when_the_data_do():
    """Data beyond a bound put the estimate on it; data inside take it off within a memory."""
    est = _rls()
    for k in range(3000):
        phi = (math.sin(0.01 * k), math.cos(0.01 * k))
        est.update(phi, 15.0 * phi[0])
    assert est.theta[0] == 10.0  # on its bound, for a reason: the truth (15) is beyond it
    left_after = None
    for k in range(15000):
        phi = (math.sin(0.01 * k), math.cos(0.01 * k))
        est.update(phi, 4.0 * phi[0])
        if left_after is None and est.theta[0] < 10.0:
            left_after = k
    assert left_after is not None and left_after < 2500  # as soon as the weighted data say < 10: within half a memory
    assert est.theta[0] == pytest.approx(4.0, abs=0.6)  # three memories on: the old data weigh e⁻³ (≈ +0.55)


# --- valve twin and loop shaping -----------------------------------------------------------------

@pytest.mark.parametrize("order, bw, zeta", [("first", 30.0, 0.7), ("second", 40.0, 0.7), ("second", 80.0, 0.4),
                                             # ω² underflows to 0: Γ = A⁻¹(Φ − I)B divided by det = 0
                                             ("second", 1e-300, 0.7)])
def test_spool_twin_matches_the_emulators_spool(order, bw, zeta):
    """The controller's discrete spool equals the emulator's (RK4 in 50 substeps) under the same held commands."""
    ts = 1e-3
    twin = SpoolModel(order, bw, zeta, ts)
    axis = HydraulicAxis(PlantParams(spool_order=order, spool_bandwidth_hz=bw, spool_damping=zeta, substeps=50))
    worst = 0.0
    for k in range(200):
        u = 3.0 if k < 60 else (-2.0 if k < 130 else 0.5 * math.sin(0.2 * k))
        axis.step(u, ts)
        worst = max(worst, abs(twin.advance(u) - axis.spool))
    assert worst < 1e-6


def test_spool_twin_input_matrix_is_identity_minus_phi_first_column():
    """Γ = (I − Φ)·e1 (as B = −A·e1), the form used where ω² underflows, equals the general A⁻¹(Φ − I)B."""
    for bw, zeta in ((40.0, 0.7), (200.0, 0.3), (5.0, 2.0)):
        spool = SpoolModel("second", bw, zeta, 1e-3)
        p00, _, p10, _, g0, g1 = spool.coefficients
        assert g0 == pytest.approx(1.0 - p00, rel=1e-9) and g1 == pytest.approx(-p10, rel=1e-9)


def test_loop_shaping_keeps_phase_and_gain_margin():
    """The scaled force loop L = (ωF/s)·S·e^(−sτ) keeps 35° of phase and 6 dB of gain margin, one of them exactly."""
    cfg = ArcnnConfig(k1=100.0, k2=2000.0, k3=250.0, force_loop_phase_margin_deg=35.0)
    model = NominalModel()
    tau = 1.5e-3
    none = SpoolModel("none", 1.0, 1.0, 1e-3)
    assert loop_gain_scale(cfg, model, none, 1e-3, 1) == 1.0  # 400 rad/s, 1.5 ms: 56° and 8 dB left
    scales = {}
    for bw, zeta in ((200.0, 0.7), (80.0, 0.7), (40.0, 0.7), (40.0, 0.4)):
        spool = SpoolModel("second", bw, zeta, 1e-3)
        s = loop_gain_scale(cfg, model, spool, 1e-3, 1)
        wf = s * (cfg.k1 + cfg.k2 / model.mass_kg + cfg.k3)
        pm = 90.0 - math.degrees(spool.phase_lag_rad(wf) + wf * tau)
        w = 1.0
        while spool.phase_lag_rad(w) + w * tau < math.pi / 2:  # phase crossover, 1 rad/s steps
            w += 1.0
        gm = w / (wf * spool.gain(w))
        assert pm >= 35.0 - 0.01 and gm >= 2.0 * (1 - 1e-2)
        assert s == 1.0 or abs(pm - 35.0) < 0.01 or abs(gm - 2.0) < 0.02
        scales[(bw, zeta)] = s
    assert scales[(200.0, 0.7)] > scales[(80.0, 0.7)] > scales[(40.0, 0.7)] > scales[(40.0, 0.4)] > 0.1


# --- the PID --------------------------------------------------------------------------------------

def test_pid_is_the_papers_law_plus_feedforward():
    c = PidController(PidConfig(kp=200.0, ki=0.0, kd=50.0), Reference(PaperSine()), 1e-3)
    yd, yd1, _, _ = PaperSine().eval(4.0)
    assert c.step(4.0, 0.1, 0.2, 0.0, 0.0) == pytest.approx(200.0 * (yd - 0.1) + 50.0 * (yd1 - 0.2))
    c = PidController(PidConfig(kp=30.0, kd=10.0, velocity_feedforward_v_per_m_s=2.67), Reference(PaperSine()), 1e-3)
    assert c.step(4.0, 0.1, 0.2, 0.0, 0.0) == pytest.approx(30.0 * (yd - 0.1) + 10.0 * (yd1 - 0.2) + 2.67 * yd1)


# --- configuration: one design, one section ------------------------------------------------------

def _rig_dict():
    from runtime.config.yamlsafe import read_config_mapping
    from conftest import CONFIGS

    return read_config_mapping(CONFIGS / "emulated-rig.yaml")


@pytest.mark.parametrize("edit, key, words", [
    (lambda a: a.update(direct={"gamma": [1.0, 1.0, 1.0, 1.0]}), "controllers.arcnn.direct", "adaptation: direct only"),
    (lambda a: a.update(gamma=[1.0, 1.0, 1.0, 1.0]), "controllers.arcnn.gamma", "unknown key"),
    (lambda a: a.update(freeze_adaptation_when_saturated=True), "controllers.arcnn.freeze_adaptation_when_saturated",
     "unknown key"),
    (lambda a: a["network"].update(gain=5.0), "controllers.arcnn.network.gain", "unknown key"),
    (lambda a: a["network"].update(initial_weight=1.0), "controllers.arcnn.network.initial_weight", "starts from 0"),
    (lambda a: a["indirect"].update(mass_range=[1.2, 2.0]), "controllers.arcnn.indirect.mass_range", "prior"),
])
def test_settings_the_design_ignores_are_refused(edit, key, words):
    from runtime.config.schema import build
    from runtime.config.tree import Config

    data = _rig_dict()
    edit(data["controllers"]["arcnn"])
    with pytest.raises(ConfigError) as err:
        build(Config, data)
    assert err.value.key_path == key
    assert words in str(err.value)


def test_arc_section_is_refused_while_arc_comes_from_arcnn():
    from runtime.config.schema import build
    from runtime.config.tree import Config

    data = _rig_dict()
    data["controllers"]["arc"] = {"k1": 10.0}
    with pytest.raises(ConfigError) as err:
        build(Config, data)
    assert err.value.key_path == "controllers.arc" and "arc_from_arcnn" in str(err.value)
    data["controllers"]["arc_from_arcnn"] = False
    del data["controllers"]["arc"]
    with pytest.raises(ConfigError) as err:
        build(Config, data)
    assert err.value.key_path == "controllers.arc" and "required" in str(err.value)


def test_direct_design_refuses_an_indirect_section(paper_cfg):
    with pytest.raises(ConfigError) as err:
        dataclasses.replace(paper_cfg.controllers.arcnn,
                            indirect=dataclasses.replace(ArcnnConfig(adaptation="indirect").indirect))
    assert err.value.key_path == "indirect"


def test_told_latency_and_delay_in_cycles_or_seconds():
    m = NominalModel(sensor_latency_s=2e-3, command_delay_s=1e-3)
    assert m.latency_cycles(1e-3) == 2 and m.delay_cycles(1e-3, 5) == 1
    assert NominalModel().delay_cycles(1e-3, 3) == 3  # not told: the loop's own
    with pytest.raises(ConfigError):
        NominalModel(sensor_latency_cycles=1, sensor_latency_s=1e-3)


@pytest.mark.parametrize("n", [2, 4])
def test_unrolled_least_squares_equals_the_general_form(n):
    """The rig's sizes run unrolled code; it must be the general algorithm to the bit."""
    import random

    rng = random.Random(n)
    fast = RegularisedLeastSquares([10.0] * n, [0.5] * n, [-5.0] * n, [5.0] * n, 0.999)
    general = RegularisedLeastSquares([10.0] * n, [0.5] * n, [-5.0] * n, [5.0] * n, 0.999)
    assert fast.update != general.update.__func__  # the unrolled form is in use
    for _ in range(2000):
        phi = [rng.gauss(0.0, 1.0) for _ in range(n)]
        y = sum(0.7 * (i + 1) * p for i, p in enumerate(phi)) + rng.gauss(0.0, 0.1)
        fast.update(phi, y)
        RegularisedLeastSquares.update(general, phi, y)
    assert fast.theta == general.theta and fast.excitation == general.excitation
    assert fast.theta[n - 1] == pytest.approx(0.7 * n, rel=0.02)


@pytest.mark.parametrize("n, unrolled", [(2, True), (3, False), (4, True), (4, False)])
def test_least_squares_refuses_a_sample_that_loses_a_pivot(n, unrolled):
    """A regressor so large that φφᵀ swamps R in double precision (a plant far outside the model)
    makes a pivot of R + φφᵀ exactly zero: the sample is dropped whole, without an exception, and
    the estimator goes on as if it had never come (the same bits as one that never saw it)."""
    import random

    def make():
        return RegularisedLeastSquares([100.0] * n, [0.5] * n, [-5.0] * n, [5.0] * n, 0.999)

    def feed(ls, phi, y):
        (ls.update if unrolled else RegularisedLeastSquares.update.__get__(ls))(phi, y)

    rng = random.Random(7)
    good = [([rng.gauss(0.0, 1.0) for _ in range(n)], rng.gauss(0.0, 1.0)) for _ in range(400)]
    swamping = [1e10] * n  # every pair of rows of φφᵀ equal: R + φφᵀ singular once R is lost in it
    with_it, without = make(), make()
    for i, (phi, y) in enumerate(good):
        feed(with_it, phi, y)
        feed(without, phi, y)
        if i == 200:
            before = (list(with_it.R), list(with_it.r), list(with_it.theta))
            feed(with_it, swamping, 3.0)  # raised ZeroDivisionError before
            assert with_it.refused_samples == 1
            assert (with_it.R, with_it.r, with_it.theta) == before
    assert with_it.theta == without.theta and with_it.R == without.R
    assert without.refused_samples == 0


def test_an_arithmetic_error_in_a_step_is_a_latched_fault_not_a_crash(rig_cfg):
    """A step that raises (a division the controller did not foresee) gives a NaN command: the
    supervisor latches NONFINITE_COMMAND and the valve goes to the safe command; the loop goes on."""
    from runtime.control.supervisor import Fault
    from runtime.sim.lockstep import LockstepRig

    with LockstepRig(rig_cfg, "arc", 1) as rig:
        for _ in range(50):
            rig.step()
        assert rig.supervisor.fault == Fault.NONE
        ctrl = rig.control.controller
        plain = ctrl.step

        def raising(*args):
            if rig.k == 60:
                return 1.0 / 0.0
            return plain(*args)

        ctrl.step = raising
        sent = [rig.step() for _ in range(30)]
        assert rig.control.errors == 1 and isinstance(rig.control.last_error, ZeroDivisionError)
        assert rig.supervisor.fault == Fault.NONFINITE_COMMAND
        safe = rig_cfg.supervisor.safe_command_v
        assert sent[10:] == [safe] * 20 and any(u != safe for u in sent[:10])


def test_rig_estimator_takes_a_told_model_whose_g3_underflows(rig_cfg):
    """βe = 5e-324 Pa (in range) makes g·βe, and so the balanced g3n, exactly 0: building the
    estimator divided by it (ZeroDivisionError); now g3n is floored as g3_of floors g3."""
    cfg = replace_path(rig_cfg, "model.bulk_modulus_pa", 5e-324)
    for name in ("arcnn", "arc"):
        c = make_controller(cfg, name)
        assert c.estimator.g3n > 0.0
        out = [c.step(k * 1e-3, 0.0, 0.0, 3.5e6, 3.5e6) for k in range(20)]
        assert all(math.isfinite(u) for u in out), name


@pytest.mark.parametrize("transport", ["direct", "bus"])
def test_a_plant_integrated_past_any_use_ends_the_run_as_diverged(rig_cfg, transport):
    """A 1 g load with one RK4 substep goes non-finite within a few samples: the controllers' least
    squares raised ZeroDivisionError and the sensor model OverflowError before; now the run ends
    as diverged."""
    from runtime.sim.runs import simulate

    cfg = replace_path(replace_path(rig_cfg, "plant.mass_kg", 0.001), "plant.substeps", 1)
    cfg = replace_path(replace_path(cfg, "sim.steady_start_s", 0.25), "sim.duration_s", 0.5)
    for name in ("arcnn", "arc", "pid"):
        r = simulate(cfg, name, 1, transport)
        assert r.metrics["diverged"], name


def test_rig_g3_follows_the_sign_of_the_command_sent(rig_cfg):
    """Spec §4: g3 (R1, R2 of eq. 6) for the direction of the command about to be sent, also when the
    network's valve-input estimate Ŵᵀh makes that sign differ from the numerator's."""
    import random

    from runtime.control.valve import g3_of

    cfg = replace_path(rig_cfg, "controllers.arcnn.indirect", dataclasses.replace(
        rig_cfg.controllers.arcnn.indirect, network_gain=0.0, network_leakage=0.0, pressure_observer_gain=1.0))
    c = make_controller(cfg, "arcnn")
    rng = random.Random(5)
    m = cfg.model
    flipped = 0
    for k in range(3000):
        if k % 100 == 0:
            c.w_hat[:] = [rng.uniform(-2.5, 2.5) for _ in c.w_hat]
        t = 10.0 + k * 1e-3
        yd, yd1, _, _ = c.reference.eval(t)
        x1, x2 = yd + rng.gauss(0.0, 1e-5), yd1 + rng.gauss(0.0, 1e-4)
        dp = rng.gauss(0.0, 2e5)
        p1, p2 = 3.5e6 + dp, 3.5e6 - dp
        u = c.step(t, x1, x2, p1, p2)
        v1, v2 = m.chamber1_dead_volume_m3 + m.area1_m2 * x1, m.chamber2_dead_volume_m3 - m.area2_m2 * x1
        expected = g3_of(p1, p2, v1, v2, c.raw_command >= 0.0, m.supply_pressure_pa, m.return_pressure_pa,
                         m.area1_m2, m.area2_m2, m.flow_gain, m.bulk_modulus_pa)
        if c.raw_command != 0.0:
            assert c.g3 == expected
        flipped += (c.raw_command >= 0.0) != (c.valve_gain_hat * c.raw_command + c.disturbance_estimate >= 0.0)
        assert u == c.raw_command or abs(c.raw_command) > 10.0
    assert flipped > 20  # the case the rule is about did occur

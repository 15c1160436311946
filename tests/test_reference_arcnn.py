"""The production paper ARCNN/ARC (configs/paper.yaml, direct laws, force channel) is the spec's.

tests/reference_arcnn.py is spec §4 written line by line, with the paper's
settings typed in from the spec (not read from the configuration, so the
test also checks that configs/paper.yaml says what the paper says).  Both
controllers see the same samples: those of a closed-loop run of the
production controller on the paper's plant, so the comparison is step by
step and not blurred by the loop's sensitivity.
"""
import pytest

from plant_emulator.model import HydraulicAxis
from runtime.control.registry import make_controller

from reference_arcnn import ReferenceArcnn

PAPER_CENTRES = [(c, c) for c in (-0.8, -0.4, 0.0, 0.4, 0.8)]
COMMON = dict(theta_min=(60.0, -20.0, -50.0, 4e-12), theta_max=(100.0, 20.0, 50.0, 10e-12),
              theta0=(60.0, 0.0, 0.0, 4e-12), b=5.0, w_min=-100.0, w_max=100.0, Ts=1e-4)
SPEC = {
    "arcnn": dict(k1=250.0, k2=100.0, k3=50.0, gamma1=(50.0, 20.0, 1e-15, 1e-10), gamma2=10.0,
                  centres=PAPER_CENTRES, w0=10.0, **COMMON),
    "arc": dict(k1=100.0, k2=80.0, k3=50.0, gamma1=(100.0, 30.0, 50.0, 1e-30), gamma2=0.0,
                centres=(), w0=0.0, **COMMON),
}


@pytest.mark.parametrize("name", ["arcnn", "arc"])
def test_production_matches_the_spec_reference(paper_cfg, name):
    ctrl = make_controller(paper_cfg, name)
    ref = ReferenceArcnn(**SPEC[name])
    axis = HydraulicAxis(paper_cfg.plant, 1)
    ctrl.reset(0.0, axis.y)
    ts = paper_cfg.loop.period_s
    assert ts == SPEC[name]["Ts"]
    worst = worst_theta = worst_w = 0.0
    n = 10000  # 1 s: the start-up transient, commands of ±100 V, estimates on and off their bounds
    for k in range(n):
        t = k * ts
        sample = (axis.y, axis.v, axis.p1, axis.p2)
        ref.theta, ref.W = list(ctrl.theta_hat), list(ctrl.w_hat)
        u = ctrl.step(t, *sample)
        u_ref = ref.step(t, *sample)
        worst = max(worst, abs(u - u_ref) / max(1.0, abs(u_ref)))
        for i, (a, b) in enumerate(zip(ctrl.theta_hat, ref.theta)):
            span = SPEC[name]["theta_max"][i] - SPEC[name]["theta_min"][i]
            worst_theta = max(worst_theta, abs(a - b) / span)
        for a, b in zip(ctrl.w_hat, ref.W):
            worst_w = max(worst_w, abs(a - b))
        axis.step(u, ts)
    assert worst < 1e-9, worst
    assert worst_theta < 1e-12, worst_theta
    assert worst_w < 1e-9, worst_w
    assert (ctrl.z1, ctrl.z2, ctrl.z3) == pytest.approx(ref.z, rel=1e-9, abs=1e-12)


def _worst_difference(cfg, name, spec, n=3000):
    ctrl = make_controller(cfg, name)
    ref = ReferenceArcnn(**spec)
    axis = HydraulicAxis(cfg.plant, 1)
    ctrl.reset(0.0, axis.y)
    worst = 0.0
    for k in range(n):
        t = k * 1e-4
        sample = (axis.y, axis.v, axis.p1, axis.p2)
        ref.theta, ref.W = list(ctrl.theta_hat), list(ctrl.w_hat)
        u = ctrl.step(t, *sample)
        worst = max(worst, abs(u - ref.step(t, *sample)) / max(1.0, abs(u)))
        axis.step(u, 1e-4)
    return worst


@pytest.mark.parametrize("change", [dict(k3=50.5), dict(gamma2=10.1), dict(gamma1=(50.0, 20.2, 1e-15, 1e-10)),
                                    dict(b=5.05)])
def test_the_comparison_sees_a_one_percent_difference(paper_cfg, change):
    """The match above can fail: 1 % on one setting of the reference is far outside its tolerance."""
    assert _worst_difference(paper_cfg, "arcnn", {**SPEC["arcnn"], **change}) > 1e-5

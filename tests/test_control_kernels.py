"""The rig controller's fast forms are its plain forms, bit for bit.

The rig ARC/ARCNN step runs generated, unrolled network kernels
(runtime.control.estimation, runtime.control.network) and a written-out
trajectory evaluation; each is compared here with the loop or helper form
it replaces, on inputs that reach the weight bounds, the dead zone, both
signs and the trajectory's start.  ``==`` on floats would let 0.0 and -0.0
pass as equal, so values are compared by their bits.
"""
import math
import random
import struct

import pytest

from runtime.control.arcnn import ArcnnConfig, ArcnnController, IndirectAdaptation
from runtime.control.model import NominalModel
from runtime.control.network import NetworkConfig
from runtime.control.trajectories import PaperSine, Reference, _product, _window


def bits(values) -> bytes:
    return struct.pack(f"<{len(values)}d", *values)


NETWORKS = {
    "rig grid 4x4": NetworkConfig(channel="input", grid=((-1.0, -0.333, 0.333, 1.0), (-1.0, -0.333, 0.333, 1.0)),
                                  width=0.5, initial_weight=0.0, weight_min=-2.5, weight_max=2.5),
    "grid 3x5, scaled": NetworkConfig(channel="input", grid=((-1.0, 0.0, 1.0), (-1.0, -0.5, 0.0, 0.5, 1.0)),
                                      input_scale=(0.8, 1.3), width=0.6, initial_weight=0.0,
                                      weight_min=-0.05, weight_max=0.08),
    "centres": NetworkConfig(channel="input", centres=((-0.5, 0.1), (0.0, 0.0), (0.7, -0.2), (0.2, 0.9)),
                             width=0.4, initial_weight=0.0, weight_min=-0.05, weight_max=0.05),
}


def rig_controller(net: NetworkConfig, dead_zone: float):
    cfg = ArcnnConfig(adaptation="indirect", network=net,
                      indirect=IndirectAdaptation(network_dead_zone_v=dead_zone, network_gain=1e5))
    return ArcnnController(cfg, NominalModel(), Reference(PaperSine()), 1e-3)


@pytest.mark.parametrize("dead_zone", [0.0, 0.02])
@pytest.mark.parametrize("name", sorted(NETWORKS))
def test_generated_network_kernels_are_the_loops(name, dead_zone):
    fast, plain = rig_controller(NETWORKS[name], dead_zone), rig_controller(NETWORKS[name], dead_zone)
    est_f, est_p, net_p = fast.estimator, plain.estimator, plain.net
    w_f, w_p = fast.w_hat, plain.w_hat
    rng = random.Random(7)
    on_bound = in_dead_zone = 0
    for k in range(3000):
        x1, x2 = rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5)
        g3 = rng.choice((1e-9, rng.uniform(0.0, 5.0) * est_f.g3n))
        eps0 = rng.gauss(0.03 if k < 1500 else -0.03, 0.05)  # drive the weights to both bounds
        net_p.evaluate(x1, x2, False)
        if k % 500 == 0:  # the first sample after a restart primes the filters
            est_f.restart()
            est_p.restart()
            wh_f = est_f._network_first(x1, x2, g3, w_f)
            est_p._network_first_generic(net_p.h, g3)
        else:
            wh_f = est_f._network_update(x1, x2, g3, eps0, w_f)
            est_p._network_update_generic(net_p.h, g3, eps0, w_p)
            assert bits([est_f.network_error]) == bits([est_p.network_error])
            in_dead_zone += abs(est_p.network_error) <= dead_zone
        wh_p = 0.0
        for j in range(net_p.n):
            wh_p += w_p[j] * net_p.h[j]
        assert bits([wh_f]) == bits([wh_p])
        assert bits(w_f) == bits(w_p)
        assert bits(est_f.g3hf) == bits(est_p.g3hf) and bits(est_f.prev_g3h) == bits(est_p.prev_g3h)
        on_bound += any(w in (NETWORKS[name].weight_min, NETWORKS[name].weight_max) for w in w_p)
    assert on_bound > 100  # the clamp was exercised
    assert (in_dead_zone > 10) == (dead_zone > 0.0)


@pytest.mark.parametrize("name", sorted(NETWORKS))
def test_generated_activation_is_evaluate_and_the_sum(name):
    c = rig_controller(NETWORKS[name], 0.0)
    net = c.net
    rng = random.Random(3)
    w = [rng.uniform(-2.0, 2.0) for _ in range(net.n)]
    for _ in range(500):
        x1, x2 = rng.uniform(-2.0, 2.0), rng.uniform(-2.0, 2.0)
        wh = c._activation(x1, x2, w)
        h = list(net.h)
        net.evaluate(x1, x2, False)
        expected = 0.0
        for j in range(net.n):
            expected += w[j] * net.h[j]
        assert bits(h) == bits(net.h)
        assert bits([wh]) == bits([expected])


def paper_sine_plain(p: PaperSine, t: float):
    """PaperSine.eval as it was written before it was written out: through _window and _product."""
    a, w = p.amplitude, p.omega
    s, c = math.sin(w * t), math.cos(w * t)
    return _product((a * s, a * w * c, -a * w * w * s, -a * w * w * w * c), _window(t, p.ramp))


@pytest.mark.parametrize("amplitude, omega, ramp", [(1.0, 1.0, 0.01), (0.05, 2.0 * math.pi * 0.7, 3.0),
                                                    (-0.3, 11.0, 0.0), (0.0, 1.0, 0.01)])
def test_written_out_paper_sine_is_window_times_sine(amplitude, omega, ramp):
    p = PaperSine(amplitude, omega, ramp)
    rng = random.Random(1)
    ts = [0.0, -0.0, -1.0, 1e-300, 1e-3, 20.0] + [rng.uniform(-1.0, 40.0) for _ in range(2000)]
    for t in ts:
        assert bits(p.eval(t)) == bits(paper_sine_plain(p, t)), t


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_a_copied_rig_controller_runs_on_its_own_state(rig_cfg, how):
    """The generated kernels are bound to their controller's lists: a copy (or an unpickled
    controller) must get its own, continue exactly as the original does, and leave it alone."""
    import copy
    import pickle

    from runtime.control.registry import make_controller

    c = make_controller(rig_cfg, "arcnn")
    c.reset(0.0, 0.0)
    samples = [(k * 1e-3, 0.1 * math.sin(k * 1e-3), 0.1 * math.cos(k * 1e-3), 3.6e6 + 2e5 * math.sin(0.01 * k),
                3.4e6 - 1e5 * math.cos(0.02 * k)) for k in range(1500)]
    for s in samples[:1000]:
        c.step(*s)
    twin = pickle.loads(pickle.dumps(c)) if how == "pickle" else copy.deepcopy(c)
    before = (list(c.w_hat), list(c.estimator.g3hf))
    u_twin = [twin.step(*s) for s in samples[1000:]]
    assert (list(c.w_hat), list(c.estimator.g3hf)) == before  # the original did not move
    assert any(w != 0.0 for w in twin.w_hat)
    u_orig = [c.step(*s) for s in samples[1000:]]
    assert bits(u_orig) == bits(u_twin)
    assert bits(c.w_hat) == bits(twin.w_hat) and bits(c.signal_values()) == bits(twin.signal_values())


def _fused_variants(rig_cfg):
    import dataclasses

    from conftest import replace_path

    ind = "controllers.arcnn.indirect"
    yield "rig arcnn", rig_cfg, "arcnn"
    yield "rig arc", rig_cfg, "arc"
    yield "raw pressures", replace_path(rig_cfg, f"{ind}.pressure_observer_gain", 1.0), "arcnn"
    yield "nominal mass", replace_path(rig_cfg, f"{ind}.estimate_mass", False), "arcnn"
    yield "no valve limit", replace_path(rig_cfg, "controllers.arcnn.valve_limit_v", 0.0), "arcnn"
    lagged = replace_path(replace_path(rig_cfg, "model.spool_order", "second"), "model.sensor_latency_cycles", 2)
    yield "second-order spool, latency and delay bridged", \
        replace_path(lagged, f"{ind}.predict", "latency_and_delay"), "arcnn"
    yield "first-order spool, latency bridged, arc", replace_path(lagged, "model.spool_order", "first"), "arc"
    sines = dataclasses.replace(rig_cfg.trajectory, kind="sines", sine_amplitudes_m=(0.2, 0.1), ramp_in_s=0.5)
    yield "sines ramped in", replace_path(rig_cfg, "trajectory", sines), "arcnn"
    yield "point to point", replace_path(rig_cfg, "trajectory.kind", "point_to_point"), "arcnn"


def test_the_fused_rig_step_is_the_plain_step(rig_cfg):
    """IndirectArcnn runs :meth:`step` with its helpers written out (runtime.control.fuse): for
    every branch the configurations take (observer, predictor, spool twin, mass, valve limit,
    trajectories) and samples that reach the pressure rails, both flow directions, the valve limit,
    a gap and a reset, its commands and every state it leaves are the plain step's, bit for bit.
    The second controller of a configuration takes the first one's fused code from fuse's cache
    (bound to its own objects); a configuration that differs in one value must not."""
    import types

    from runtime.control.indirect import IndirectArcnn
    from runtime.control.registry import make_controller

    def state(c):
        est = c.estimator
        floats = [c.z1, c.z2, c.z3, c.alpha2, c.da_dt, c.da_dx1, c.da_dx2, c.raw_command, c.g3,
                  c.reference_position, c._p1_hat, c._p2_hat, c._b1, c._b2, est.force_error, est.flow_error,
                  est.network_error, est.x2d, est.x2f, est.x3f, est.sff, est.onef, est.x3d, est.fcf, est.fuf,
                  est.g3xf, c.spool.position, c.spool.rate, *c.signal_values(), *c.w_hat, *c.history.buf,
                  *est.force.R, *est.force.r, *est.force.theta, *est.flow.R, *est.flow.r, *est.flow.theta,
                  *est.g3hf, *est.prev_g3h]
        return bits(floats), (c.saturated, c.history.head, est.force.refused_samples, est.started)

    for label, cfg, name in _fused_variants(rig_cfg):
        first, fused, plain = make_controller(cfg, name), make_controller(cfg, name), make_controller(cfg, name)
        assert fused.fused_step_source is not None and fused.step.__func__ is not IndirectArcnn.step, label
        assert fused.step.__func__.__code__ is first.step.__func__.__code__, label  # from the cache
        assert fused.step.__func__.__globals__ is not first.step.__func__.__globals__, label
        plain_step = types.MethodType(IndirectArcnn.step, plain)
        rng = random.Random(11)
        ps, pr = cfg.model.supply_pressure_pa, cfg.model.return_pressure_pa
        large = 0
        for c in (first, fused, plain):
            c.reset(0.0, 0.01)
        for k in range(4000):
            t = k * 1e-3
            if k == 1500:
                for c in (first, fused, plain):
                    c.notice_gap(3)
            if k == 3000:
                for c in (first, fused, plain):
                    c.reset(t, -0.02)
            x1 = 0.4 * math.sin(0.9 * t) + rng.gauss(0.0, 0.02 if k % 700 < 50 else 1e-4)
            x2 = 0.36 * math.cos(0.9 * t) + rng.gauss(0.0, 1e-3)
            dp = rng.gauss(0.0, 1.5e6)
            p1, p2 = 3.5e6 + dp, 3.5e6 - dp
            if k % 97 == 0:
                p1, p2 = ps, pr  # on the rails
            elif k % 89 == 0:
                p1, p2 = pr, ps + 1e5
            u_1 = first.step(t, x1, x2, p1, p2)
            u_f = fused.step(t, x1, x2, p1, p2)
            u_p = plain_step(t, x1, x2, p1, p2)
            assert bits([u_1]) == bits([u_f]) == bits([u_p]), (label, k)
            assert state(first) == state(fused) == state(plain), (label, k)
            large += abs(fused.raw_command) >= 10.0
        assert large > 10, label  # commands beyond the valve limit (saturated where there is one)


@pytest.mark.parametrize("name, calls", [("arcnn", ["step", "update"]), ("arc", ["step"])])
def test_the_fused_rig_step_calls_only_the_network_kernel(rig_cfg, name, calls):
    """The rig step's helpers are written out: a step makes no Python call but the generated
    network kernel's (the plain step made a dozen)."""
    import sys

    from runtime.control.registry import make_controller

    c = make_controller(rig_cfg, name)
    c.reset(0.0, 0.0)
    seen = []

    def profile(frame, event, arg):
        if event == "call":
            seen.append(frame.f_code.co_name)

    c.step(0.0, 0.0, 0.0, 3.5e6, 3.5e6)  # the first sample primes the filters
    sys.setprofile(profile)
    try:
        c.step(1e-3, 1e-4, 0.01, 3.6e6, 3.4e6)
    finally:
        sys.setprofile(None)
    assert seen == calls


# --- runtime.control.fuse on a small program of its own ------------------------------------------

def _toy_sign(x, lo=-1.0):
    if x < 0.0:
        return lo
    elif x == 0.0:
        return 0.0
    return 1.0


def _toy_pair(a, b):
    return a * b, a - b


class _ToyPart:
    fixed_attributes = frozenset(("k", "neg", "items"))

    def __init__(self):
        self.k, self.neg, self.items, self.count = 3.0, -2.0, [1.0, 2.5], 0

    def bump(self, x):
        self.count += 1
        if x > self.k:
            return self.neg ** 2 + x  # (-2.0) ** 2, not -(2.0 ** 2)
        y = x
        for v in self.items:
            y = y + v
        return y


class _Toy:
    fixed_attributes = frozenset(("part", "scale"))

    def __init__(self, scale):
        self.part, self.scale = _ToyPart(), scale

    def step(self, x):
        part = self.part
        s = _toy_sign(x)
        p, q = _toy_pair(x, s)
        r = part.bump(p * self.scale)
        if self.scale > 1.0:
            r = r + q
        return r + s


@pytest.mark.parametrize("scale", [0.5, 2.0])
def test_fuse_writes_out_returns_defaults_loops_and_fixed_values(scale):
    """fuse on a program with early returns, an elif, a default argument, a tuple return, a loop,
    a fixed negative number under ``**`` and a branch a fixed value decides: the same results
    and the same state as the plain method, and no Python call left."""
    import sys
    import types

    from runtime.control.fuse import fuse

    fused_toy, plain_toy = _Toy(scale), _Toy(scale)
    fused, source = fuse(_Toy.step, fused_toy, allowed_modules=(__name__,))
    assert fused is not None and "**" in source
    plain = types.MethodType(_Toy.step, plain_toy)
    for x in (-3.0, -0.0, 0.0, 0.7, 1.4, 2.9, 5.0, 1e300, -1e-300):
        assert bits([fused(x)]) == bits([plain(x)]), x
    assert fused_toy.part.count == plain_toy.part.count == 9
    seen = []
    sys.setprofile(lambda frame, event, arg: seen.append(frame.f_code.co_name) if event == "call" else None)
    try:
        fused(5.0)
    finally:
        sys.setprofile(None)
    assert seen == ["step"]
    again, _ = fuse(_Toy.step, _Toy(scale), allowed_modules=(__name__,))  # from the cache ...
    assert again.__func__.__code__ is fused.__func__.__code__
    other, _ = fuse(_Toy.step, _Toy(scale + 0.25), allowed_modules=(__name__,))  # ... not for another value
    assert other.__func__.__code__ is not fused.__func__.__code__


def test_a_rebound_fixed_attribute_is_caught_once_a_run():
    """``fixed_attributes`` is a promise the fused step relies on (it took their values as literals):
    rebinding one after construction must not go unnoticed.  Every simulation checks it when it
    finishes (runtime.sim.direct.finish), so all the suite's runs guard the promise."""
    import dataclasses

    from runtime.config.tree import load_config
    from runtime.control.fuse import fused_assumptions_hold
    from runtime.node.control_side import ControlSide
    from runtime.sim.direct import finish, simulate_direct

    cfg = load_config()
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration_s=0.2, steady_start_s=0.1))
    side = ControlSide(cfg, "arcnn")
    ctrl = side.controller
    assert ctrl.fused_step_source is not None and ctrl.fused_step_holds()
    assert fused_assumptions_hold(ctrl.step)
    side.reset(0.0, 0.0)
    for k in range(50):
        side.step(k * 1e-3, 0.0, 0.0, 3.5e6, 3.5e6)
    assert ctrl.fused_step_holds()  # stepping and reset change state, never a fixed attribute
    fixed = sorted(type(ctrl).fixed_attributes)
    assert fixed
    name = fixed[0]
    value = getattr(ctrl, name)
    setattr(ctrl, name, value + 1.0 if isinstance(value, float) else object())
    assert not ctrl.fused_step_holds()
    result = simulate_direct(cfg, "pid", 1)  # any finished run; the controller is what is checked
    with pytest.raises(RuntimeError, match="fixed attribute changed"):
        finish(result, cfg, 0.0, ctrl)
    setattr(ctrl, name, value)
    assert ctrl.fused_step_holds()
    # A held object's fixed attribute (the estimator's filter factor, taken as a literal) counts too;
    # its plain state (the force error) does not.
    est = ctrl.estimator
    a = est.a
    est.force_error = 123.0
    assert ctrl.fused_step_holds()
    est.a = a * 0.5
    assert not ctrl.fused_step_holds()
    est.a = a
    assert ctrl.fused_step_holds()


# Random valid configurations over the keys whose values the fused step takes as literals or whose
# branches it takes at once (gains, limits, estimator and network settings, the told spool, latency
# and delay, the model, the period, the trajectory).  Checked on 1674 of them (seeds 1-3, 600 steps)
# when the fused step came; the test keeps 40.
_FUZZED_KEYS = {
    "controllers.arcnn.k1": [1.0, 30.0, 100.0, 1e3, 1e4],
    "controllers.arcnn.k2": [10.0, 2000.0, 1e5],
    "controllers.arcnn.k3": [1.0, 250.0, 5e4],
    "controllers.arcnn.valve_limit_v": [0.0, 1.0, 10.0, 100.0],
    "controllers.arcnn.force_loop_phase_margin_deg": [0.0, 20.0, 60.0],
    "controllers.arcnn.valve_gain_estimate": [True, False],
    "controllers.arcnn.indirect.filter_rad_s": [1.0, 30.0, 300.0],
    "controllers.arcnn.indirect.memory_s": [0.05, 5.0, 1e4],
    "controllers.arcnn.indirect.estimate_mass": [True, False],
    "controllers.arcnn.indirect.network_gain": [0.0, 10.0, 1e4],
    "controllers.arcnn.indirect.network_leakage": [0.0, 0.1, 50.0],
    "controllers.arcnn.indirect.network_dead_zone_v": [0.0, 0.01, 1.0],
    "controllers.arcnn.indirect.network_normalisation": [0.0, 1.0, 1e3],
    "controllers.arcnn.indirect.predict": ["none", "latency", "latency_and_delay"],
    "controllers.arcnn.indirect.pressure_observer_gain": [1e-4, 0.2, 1.0],
    "controllers.arcnn.network.channel": ["input", "none"],
    "controllers.arcnn.network.width": [0.01, 0.5, 5.0],
    "controllers.arcnn.network.weight_max": [0.1, 2.5, 50.0],
    "model.spool_order": ["none", "first", "second"],
    "model.spool_bandwidth_hz": [20.0, 80.0, 400.0],
    "model.sensor_latency_cycles": [0, 1, 3],
    "model.command_delay_cycles": [0, 1, 2, 4],
    "model.mass_kg": [5.0, 40.0, 400.0],
    "model.supply_pressure_pa": [3e6, 7e6, 2.1e7],
    "loop.period_s": [1e-4, 5e-4, 1e-3, 4e-3],
    "trajectory.kind": ["paper", "sines", "point_to_point"],
}


def test_the_fused_step_is_the_plain_step_on_random_configurations():
    import types

    from runtime.config.tree import load_config
    from runtime.control.indirect import IndirectArcnn
    from runtime.control.registry import make_controller
    from runtime.errors import ConfigError

    r = random.Random(20261223)
    compared = 0
    for i in range(40):
        sets = [f"{k}={str(r.choice(v)).lower() if isinstance(v[0], bool) else r.choice(v)}"
                for k, v in _FUZZED_KEYS.items() if r.random() < 0.5]
        try:
            cfg = load_config(sets=sets)
        except ConfigError:
            continue  # a combination the configuration refuses (said with its key at load)
        for name in ("arcnn", "arc"):
            fused, plain = make_controller(cfg, name), make_controller(cfg, name)
            assert fused.fused_step_source is not None, sets
            plain_step = types.MethodType(IndirectArcnn.step, plain)
            ps = cfg.model.supply_pressure_pa
            rng = random.Random(i)
            fused.reset(0.0, 0.0)
            plain.reset(0.0, 0.0)
            for k in range(300):
                t = k * cfg.loop.period_s
                if k == 150:
                    fused.notice_gap(2)
                    plain.notice_gap(2)
                x1, x2 = 0.3 * math.sin(t) + rng.gauss(0, 1e-3), 0.3 * math.cos(t) + rng.gauss(0, 1e-2)
                dp = rng.gauss(0, 0.3 * ps)
                p1, p2 = (1.1 * ps, -1e5) if k % 53 == 0 else (0.5 * ps + dp, 0.5 * ps - dp)
                u_f, u_p = fused.step(t, x1, x2, p1, p2), plain_step(t, x1, x2, p1, p2)
                assert bits([u_f]) == bits([u_p]), (name, sets, k)
                assert bits(fused.signal_values()) == bits(plain.signal_values()), (name, sets, k)
            compared += 1
    assert compared >= 40  # most draws are valid configurations


def test_fusing_many_configurations_keeps_a_bounded_number_of_sources():
    """A sweep over a controller's gains fuses a new source every run: those kept for tracebacks
    (linecache) are bounded, or a long sweep's workers grow without end (~30 kB a run before)."""
    import linecache

    from runtime.config.tree import load_config
    from runtime.control import fuse
    from runtime.control.registry import make_controller

    for i in range(fuse.MAX_SOURCES_SHOWN + 40):
        ctrl = make_controller(load_config(sets=[f"controllers.arcnn.k1={1000.0 + 0.5 * i}"]), "arcnn")
    fused = [name for name in linecache.cache if name.startswith("<fused ")]
    assert 0 < len(fused) <= fuse.MAX_SOURCES_SHOWN
    # The newest one still shows its lines in a traceback.
    filename = ctrl.step.__func__.__code__.co_filename
    assert filename in fused and "def step" in "".join(linecache.getlines(filename))


def test_controllers_built_on_several_threads_at_once_all_fuse():
    """The bounded traceback sources are shared: building controllers on threads at once must not
    raise while the oldest are dropped (the review found a KeyError there)."""
    import threading

    from runtime.config.tree import load_config
    from runtime.control import fuse
    from runtime.control.registry import make_controller

    cfgs = [load_config(sets=[f"controllers.arcnn.k1={2000.0 + 0.25 * i}"]) for i in range(fuse.MAX_SOURCES_SHOWN + 24)]
    errors, built = [], []

    def build(part):
        try:
            for cfg in part:
                built.append(make_controller(cfg, "arcnn").fused_step_source is not None)
        except Exception as exc:  # noqa: BLE001 - the test reports what any thread raised
            errors.append(exc)

    threads = [threading.Thread(target=build, args=(cfgs[i::4],)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors and len(built) == len(cfgs) and all(built)

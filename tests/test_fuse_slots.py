"""fuse's slots: an instance that differs from an earlier one only in fixed floats no decision
read (a gain sweep) reuses the earlier rewrite, compiled with its own values, and gets the code
a rewrite of its own would give.

The toys are programs of this module (``allowed_modules=(__name__,)``); the last tests use the
rig controllers.  Floats are compared by their bits (0.0 and -0.0 differ).
"""
import math
import random
import types

import pytest

from runtime.control import fuse as fuse_module
from runtime.control.fuse import fuse, fused_assumptions_hold

from fuse_helpers import bits, code_key, rewritten_alone


@pytest.fixture()
def fresh_cache(monkeypatch):
    """An empty cache of rewrites, and a count of the rewrites fuse makes."""
    monkeypatch.setattr(fuse_module, "_FUSED", {})
    calls = []
    rewrite = fuse_module._rewrite

    def counted(*args, **kw):
        calls.append(args[1])
        return rewrite(*args, **kw)

    monkeypatch.setattr(fuse_module, "_rewrite", counted)
    return calls


class _Gains:
    fixed_attributes = frozenset(("k", "limit", "lam"))

    def __init__(self, k, limit=2.0, lam=0.5):
        self.k, self.limit, self.lam = k, limit, lam
        self.state = 0.0

    def clamp(self, u, limit):
        if limit > 0.0:  # decided by a fixed value passed in: limit is no slot
            if u > limit:
                return limit
            if u < -limit:
                return -limit
        return u

    def step(self, x):
        a = self.lam  # bound once to a fixed value, then decided on
        if a < 1.0:
            self.state = self.state + a * (x - self.state)
        else:
            self.state = x
        u = self.k * self.state - 0.25 * self.k
        u = self.clamp(u, self.limit)
        return u


# Values that flip each decision, change sign, are zero of both signs, tiny and huge.
_GAINS = [(3.0, 2.0, 0.5), (7.25, 2.0, 0.5), (-4.0, 2.0, 0.5), (0.0, 2.0, 0.5), (-0.0, 2.0, 0.5),
          (5e-324, 2.0, 0.5), (1e300, 2.0, 0.5), (3.0, -1.0, 0.5), (3.0, 0.0, 0.5), (3.0, 2.0, 1.0),
          (3.0, 2.0, 1.5), (2.5, 3.5, 0.25), (math.pi, 1.0, 0.125)]


def test_each_instance_gets_the_code_a_rewrite_of_its_own_gives_and_the_plain_methods_bits(fresh_cache):
    for k, limit, lam in _GAINS:
        inst = _Gains(k, limit, lam)
        fused, source = fuse(_Gains.step, inst, allowed_modules=(__name__,))
        alone, alone_source = rewritten_alone(_Gains.step, _Gains(k, limit, lam), allowed_modules=(__name__,))
        assert fused is not None and alone is not None
        assert code_key(fused.__func__.__code__) == code_key(alone.__func__.__code__), (k, limit, lam)
        assert source == alone_source
        plain, twin = types.MethodType(_Gains.step, _Gains(k, limit, lam)), _Gains(k, limit, lam)
        fused_twin = fuse(_Gains.step, twin, allowed_modules=(__name__,))[0]
        for x in (0.0, 1.5, -2.0, 40.0, -1e-3):
            assert bits(fused_twin(x)) == bits(plain(x)), (k, limit, lam, x)


def test_a_gain_no_decision_reads_is_a_slot_and_a_decided_value_is_not(fresh_cache):
    fuse(_Gains.step, _Gains(3.0), allowed_modules=(__name__,))
    (entries,) = fuse_module._FUSED.values()
    assert [path for path in entries[0]["slots"]] == [("k",)]
    assert "_fused_slot_0_" in entries[0]["template"] and "0.5" in entries[0]["template"]


def test_a_sweep_over_a_slot_rewrites_once_and_checks_once(fresh_cache):
    for i in range(20):
        fused = fuse(_Gains.step, _Gains(1.0 + 0.1 * i), allowed_modules=(__name__,))[0]
        assert bits(fused(1.0)) == bits(types.MethodType(_Gains.step, _Gains(1.0 + 0.1 * i))(1.0))
    # the first instance's rewrite, and one more to check the template with other values
    assert len(fresh_cache) == 2


def test_a_sign_change_or_a_flipped_decision_is_a_rewrite_of_its_own(fresh_cache):
    fuse(_Gains.step, _Gains(3.0), allowed_modules=(__name__,))
    fuse(_Gains.step, _Gains(-3.0), allowed_modules=(__name__,))  # another sign: another template
    fuse(_Gains.step, _Gains(3.0, lam=1.5), allowed_modules=(__name__,))  # decided on: exact
    assert len(fresh_cache) == 3


def test_the_guard_sees_a_slot_rebound_after_a_template_build(fresh_cache):
    fuse(_Gains.step, _Gains(3.0), allowed_modules=(__name__,))
    inst = _Gains(4.0)
    fused = fuse(_Gains.step, inst, allowed_modules=(__name__,))[0]
    assert fused_assumptions_hold(fused)
    inst.k = 4.5  # fixed_attributes promises this never happens: the check must say so
    assert not fused_assumptions_hold(fused)


def test_a_template_whose_slot_lost_its_path_is_caught_by_the_check(fresh_cache, monkeypatch):
    """A literal written without its path (a bug in the bookkeeping) bakes the first instance's
    value into the template: the check at the first reuse must find it and serve a rewrite."""
    real = fuse_module._Fuser.constant
    dropped = []

    def constant_losing_one_path(self, attr, value, path=None):
        node = real(self, attr, value, path)
        if attr == "k" and not dropped:  # the first of k's two literals loses its path
            dropped.append(True)
            delattr(node, fuse_module._FIXED_PATH)
        return node

    monkeypatch.setattr(fuse_module._Fuser, "constant", constant_losing_one_path)
    fuse(_Gains.step, _Gains(3.0), allowed_modules=(__name__,))
    inst = _Gains(5.0)
    fused = fuse(_Gains.step, inst, allowed_modules=(__name__,))[0]
    plain = types.MethodType(_Gains.step, _Gains(5.0))
    assert bits(fused(1.0)) == bits(plain(1.0))
    assert "5.0" in fused.__func__.__code__.co_consts or 5.0 in fused.__func__.__code__.co_consts


# --- the rig controllers ----------------------------------------------------------------------------

_SWEPT = {
    "controllers.arcnn.k1": (50.0, 3000.0),
    "controllers.arcnn.k2": (20.0, 800.0),
    "controllers.arcnn.k3": (1.0, 1e5),
    "controllers.arcnn.indirect.filter_rad_s": (5.0, 400.0),
    "controllers.arcnn.indirect.network_gain": (0.0, 50.0),
    "controllers.arcnn.indirect.memory_s": (0.5, 20.0),
    "model.mass_kg": (5.0, 400.0),
    "model.bulk_modulus_pa": (2e8, 2e9),
}


@pytest.mark.parametrize("name", ["arcnn", "arc"])
def test_a_sweep_of_the_rig_controller_gets_a_rewrites_code_at_every_point(name, fresh_cache):
    from runtime.config.tree import load_config
    from runtime.control.indirect import IndirectArcnn
    from runtime.control.registry import make_controller
    from runtime.errors import ConfigError

    r = random.Random(20261224)
    built = 0
    for _ in range(12):
        sets = [f"{k}={r.uniform(lo, hi)!r}" for k, (lo, hi) in _SWEPT.items() if r.random() < 0.6]
        try:
            cfg = load_config(sets=sets)
        except ConfigError:
            continue
        ctrl = make_controller(cfg, name)
        alone = make_controller(cfg, name)
        alone_step, _ = rewritten_alone(IndirectArcnn.step, alone)
        assert code_key(ctrl.step.__func__.__code__) == code_key(alone_step.__func__.__code__), sets
        plain = make_controller(cfg, name)
        plain_step = types.MethodType(IndirectArcnn.step, plain)
        ctrl.reset(0.0, 0.0)
        plain.reset(0.0, 0.0)
        ps = cfg.model.supply_pressure_pa
        for k in range(200):
            t = k * cfg.loop.period_s
            args = (t, 0.3 * math.sin(t), 0.3 * math.cos(t), 0.55 * ps, 0.45 * ps)
            assert bits(ctrl.step(*args)) == bits(plain_step(*args)), (sets, k)
        built += 1
    assert built >= 10


@pytest.mark.parametrize("keys", [("controllers.arcnn.k1",),
                                  ("controllers.arcnn.k1", "controllers.arcnn.k2", "controllers.arcnn.k3",
                                   "controllers.arcnn.indirect.filter_rad_s",
                                   "controllers.arcnn.indirect.network_gain")])
def test_a_gain_sweep_of_the_rig_arcnn_rewrites_its_step_twice(fresh_cache, keys):
    """Gains and filter bandwidths are slots: 15 points, one rewrite and its check.  (Values that
    reach the step inside tuples, the geometry or the least squares' priors and bounds, and
    values a decision reads, are exact: each of their points is a rewrite, as before.)"""
    from runtime.config.tree import load_config
    from runtime.control.registry import make_controller

    r = random.Random(7)
    for _ in range(15):
        sets = [f"{k}={r.uniform(*_SWEPT[k])!r}" for k in keys]
        make_controller(load_config(sets=sets), "arcnn")
    assert len(fresh_cache) == 2


def test_a_fill_that_cannot_be_compiled_leaves_the_plain_method(fresh_cache, monkeypatch):
    """A reuse compiles its fill outside the rewrite: what the rewrite falls back from (CPython
    refusing the code) must leave the plain method there too, not fail the construction."""
    fuse(_Gains.step, _Gains(3.0), allowed_modules=(__name__,))  # the template
    fuse(_Gains.step, _Gains(4.0), allowed_modules=(__name__,))  # checked once: a rewrite of its own

    real = compile

    def refusing(source, filename, mode, *a, **kw):
        if filename.startswith("<fused "):
            raise RecursionError("maximum recursion depth exceeded during compilation")
        return real(source, filename, mode, *a, **kw)

    monkeypatch.setattr(fuse_module, "compile", refusing, raising=False)
    fused, source = fuse(_Gains.step, _Gains(5.0), allowed_modules=(__name__,))
    assert fused is None and source is None

"""An outsider's review of runtime.control.fuse: programs it must write out as the plain
method runs them (or leave as calls), and rebound fixed objects its guard must notice.

Each toy here is a small program of this module (``allowed_modules=(__name__,)``), so that the
case is fuse's own, not the rig step's; the last tests use the rig controller.  Floats are
compared by their bits (0.0 and -0.0 differ).
"""
import struct
import types
import warnings

import pytest

from runtime.control.fuse import fuse, fused_assumptions_hold


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


def fused_and_plain(cls, instance, **kw):
    fused, source = fuse(cls.step, instance, allowed_modules=(__name__,), **kw)
    assert fused is not None, "fuse refused the toy"
    return fused, types.MethodType(cls.step, instance), source


# --- fuse's cache: a nested tuple (or one holding None) is a literal of the code --------------------

class _Pairs:
    fixed_attributes = frozenset(("pairs",))

    def __init__(self, pairs):
        self.pairs = pairs

    def total(self, x):
        y = x
        for a, b in self.pairs:
            y = y + a * b
        return y

    def step(self, x):
        y = self.total(x)
        return y


class _Optional:
    fixed_attributes = frozenset(("opt",))

    def __init__(self, opt):
        self.opt = opt

    def step(self, x):
        return x * self.opt[1]


@pytest.mark.parametrize("cls, first, second", [
    (_Pairs, ((1.0, 2.0),), ((3.0, 4.0),)),
    (_Optional, (None, 2.0), (None, 3.0)),
])
def test_the_cache_does_not_hand_out_code_with_another_instances_literal_tuple(cls, first, second):
    """The fused code takes a nested tuple (or one holding None) as a literal: a second instance
    whose tuple differs must not get the first one's code from the cache."""
    fused_and_plain(cls, cls(first))
    fused, plain, _ = fused_and_plain(cls, cls(second))
    for x in (0.0, 1.5, -2.0):
        assert bits(fused(x)) == bits(plain(x)), x


# --- a fixed object is fixed by identity, not by its contents ----------------------------------------

class _Items:
    fixed_attributes = frozenset(("items",))

    def __init__(self):
        self.items = []  # changed in place only, as fixed_attributes allows

    def first(self, x):
        if self.items:
            return x + self.items[0]
        return x

    def step(self, x):
        y = self.first(x)
        if self.items == []:
            y = y - 1.0
        return y


def test_the_truth_and_contents_of_a_fixed_list_stay_tests_of_the_running_code():
    """A fixed list is never rebound but may change in place: its truth and its ``==`` are not
    known when fuse runs, only its identity."""
    toy = _Items()
    fused, plain, _ = fused_and_plain(_Items, toy)
    assert bits(fused(2.0)) == bits(plain(2.0))
    toy.items.append(0.5)
    assert bits(fused(2.0)) == bits(plain(2.0)) == bits(2.5)


# --- a fixed number of a float subclass keeps its own arithmetic --------------------------------------

class _Gain:
    fixed_attributes = frozenset(("k",))

    def __init__(self, k):
        self.k = k

    def step(self, x):
        return x / self.k


def test_a_fixed_numpy_float_is_not_made_a_python_float():
    """``1.0 / np.float64(0.0)`` is inf (numpy's division), ``1.0 / 0.0`` raises: a fixed value of
    a float subclass written as a plain literal would raise where the plain step does not (the
    node turns ZeroDivisionError into a NaN command)."""
    np = pytest.importorskip("numpy")
    fused, plain, _ = fused_and_plain(_Gain, _Gain(np.float64(0.0)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        expected = plain(1.0)
        assert expected == float("inf")
        got = fused(1.0)
    assert bits(got) == bits(expected) and type(got) is type(expected)


# --- a bound method of another object runs with its own self -------------------------------------------

class _Scale:
    fixed_attributes = frozenset(("k",))

    def __init__(self, k):
        self.k = k

    def apply(self, x):
        return self.k * x


class _Holder:
    fixed_attributes = frozenset(("k", "scale"))

    def __init__(self):
        self.k = 5.0
        self.scale = _Scale(2.0)
        self.callback = self.scale.apply  # a method of another object, held by this one

    def step(self, x):
        y = self.callback(x)
        return y


def test_a_held_method_of_another_object_is_not_given_the_holder_as_self():
    fused, plain, _ = fused_and_plain(_Holder, _Holder())
    assert bits(fused(3.0)) == bits(plain(3.0)) == bits(6.0)


# --- a keyword-only parameter is not taken from a global of the same name -------------------------------

offset = 100.0  # a global that happens to share the keyword-only parameter's name


def _shifted(a, *, offset):
    return a + offset


class _KeywordOnly:
    fixed_attributes = frozenset()

    def step(self, x):
        y = _shifted(x)  # a TypeError in the plain method (offset is missing)
        return y


def test_a_call_missing_a_keyword_only_argument_still_raises():
    fused, plain, _ = fused_and_plain(_KeywordOnly, _KeywordOnly())
    with pytest.raises(TypeError):
        plain(1.0)
    with pytest.raises(TypeError):
        fused(1.0)


# --- a statement list an early return puts in two branches is written out once per branch --------------

def _triple(u):
    v = u * 3.0
    return v


def _middle(u):
    v = u + 1.0
    w = _triple(u)
    return v * w


def _outer(x):
    if x > 0.0:
        if x > 100.0:
            return 0.0
        x = x + 0.0
    if x > -1e300:  # after the first if: in both branches of its lowered form
        y = _middle(x)
    else:
        y = x
    return y


class _Nested:
    fixed_attributes = frozenset()

    def step(self, x):
        y = _outer(x)
        return y


@pytest.mark.parametrize("max_depth", [2, 3, 6])
def test_an_early_return_that_shares_the_rest_keeps_each_copys_locals_apart(max_depth):
    """``_lower_returns`` puts what follows an ``if`` with a return into both of its branches; the
    two copies are then written out separately, and a call left at the depth limit in one must
    not be written out later over locals still in use around it."""
    fused, plain, source = fused_and_plain(_Nested, _Nested(), max_depth=max_depth)
    for x in (-2.0, 0.5, 2.0, 500.0):
        assert bits(fused(x)) == bits(plain(x)), (x, source)


# --- the guard: a fixed object rebound to another of the same type --------------------------------------

def _rig():
    from runtime.config.tree import load_config
    from runtime.control.registry import make_controller

    ctrl = make_controller(load_config(), "arcnn")
    assert ctrl.fused_step_source is not None and ctrl.fused_step_holds()
    return ctrl


@pytest.mark.parametrize("rebind", [
    lambda c: setattr(c, "w_hat", list(c.w_hat)),
    lambda c: setattr(c, "theta_hat", list(c.theta_hat)),
    lambda c: setattr(c.estimator.force, "theta", list(c.estimator.force.theta)),
    lambda c: setattr(c.history, "buf", list(c.history.buf)),
])
def test_a_fixed_list_rebound_to_an_equal_new_list_is_caught(rebind):
    """The fused step holds the fixed lists themselves (it updates ``w_hat`` in place): a new list
    of the same type and contents in their place leaves the fused step working on the old one."""
    ctrl = _rig()
    rebind(ctrl)
    assert not ctrl.fused_step_holds()
    assert not fused_assumptions_hold(ctrl.step)


def test_a_shared_fixed_object_rebound_in_both_places_is_caught():
    """``spool`` is one object held by the controller and its estimator: rebound in both to a new
    one, the aliasing still agrees, but the fused step still moves the old one."""
    import copy

    ctrl = _rig()
    spool = copy.copy(ctrl.spool)
    ctrl.spool = spool
    ctrl.estimator.spool = spool
    assert not ctrl.fused_step_holds()


def test_the_guard_holds_for_the_instance_it_was_built_for_and_for_copies():
    import copy
    import pickle

    ctrl = _rig()
    ctrl.reset(0.0, 0.0)
    for k in range(20):
        ctrl.step(k * 1e-3, 0.0, 0.0, 3.5e6, 3.5e6)
    assert ctrl.fused_step_holds()
    for twin in (copy.deepcopy(ctrl), pickle.loads(pickle.dumps(ctrl))):
        assert twin.fused_step_source is not None and twin.fused_step_holds()
        assert twin.step.__func__.__globals__["_w_hat_1_fixed"] is twin.w_hat


# --- a global that shares the fused method's name ---------------------------------------------------

import math  # noqa: E402

evaluate = math.sqrt  # a C function (it stays a call) named as the toy's method


class _SameName:
    fixed_attributes = frozenset()

    def evaluate(self, x):
        y = evaluate(x)  # the module's global, not this method
        return y + 1.0


def test_a_global_named_as_the_fused_method_is_not_the_fused_method():
    toy = _SameName()
    fused, _ = fuse(_SameName.evaluate, toy, allowed_modules=(__name__,))
    assert fused is not None
    assert bits(fused(9.0)) == bits(toy.evaluate(9.0)) == bits(4.0)


# --- module globals the fused code took, rebound since -------------------------------------------------

_RATE = 2.0


def _rated(x):
    return x * _RATE


class _Rated:
    fixed_attributes = frozenset()

    def step(self, x):
        y = _rated(x)
        return y


def _doubled_rate(x):
    return x * (2.0 * _RATE)


@pytest.mark.parametrize("name, value", [("_RATE", 3.0), ("_rated", _doubled_rate)])
def test_a_module_global_rebound_since_is_not_taken_from_the_cache(monkeypatch, name, value):
    """The plain method looks its globals up each call; the fused code holds what they were when
    it was built.  Once one is rebound (a test's spy, a reload), a controller built after must
    not get the old code from the cache, and the one built before must fail its check."""
    import sys

    before, _, _ = fused_and_plain(_Rated, _Rated())
    assert fused_assumptions_hold(before)
    monkeypatch.setattr(sys.modules[__name__], name, value)
    assert not fused_assumptions_hold(before)
    fused, plain, _ = fused_and_plain(_Rated, _Rated())
    assert bits(fused(1.5)) == bits(plain(1.5)) != bits(before(1.5))
    assert fused_assumptions_hold(fused)


# --- a written-out body CPython will not compile ------------------------------------------------------

def test_a_body_too_deep_to_compile_leaves_the_plain_method(tmp_path, monkeypatch):
    """Each early return of a written-out helper nests what follows it one level deeper; past
    CPython's 100 levels of indentation the fused source does not compile.  fuse must leave the
    plain method (as for a function without source), not fail the controller's construction."""
    import importlib

    lines = ["def guards(x):"]
    for i in range(120):
        lines += [f"    if x == {i}.0:", f"        return {i}.0", "    x = x + 0.0"]
    lines.append("    return -1.0")
    (tmp_path / "fuse_review_guards.py").write_text("\n".join(lines) + "\n")
    (tmp_path / "fuse_review_deep.py").write_text(
        "from fuse_review_guards import guards\n\n\n"
        "class Deep:\n"
        "    fixed_attributes = frozenset()\n\n"
        "    def step(self, x):\n"
        "        y = guards(x)\n"
        "        return y\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    deep = importlib.import_module("fuse_review_deep")
    fused, source = fuse(deep.Deep.step, deep.Deep(), allowed_modules=("fuse_review_",))
    if fused is not None:  # (a CPython that compiles it must run it as the plain method does)
        assert [fused(float(x)) for x in (0, 57, 119, 500)] == [0.0, 57.0, 119.0, -1.0]
    else:
        assert source is None


# --- checked sound: a source edited on disk after import is not what runs ---------------------------

def test_a_helper_edited_on_disk_after_import_is_left_a_call(tmp_path, monkeypatch):
    """inspect.getsource reads the file as it is now; fuse writes a helper out only if that
    source compiles to the code that runs, so an edit after import changes nothing."""
    import importlib
    import linecache

    (tmp_path / "fuse_review_edited.py").write_text(
        "def helper(x):\n    return x * 2.0\n\n\n"
        "class Edited:\n"
        "    fixed_attributes = frozenset()\n\n"
        "    def step(self, x):\n"
        "        y = helper(x)\n"
        "        return y\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    mod = importlib.import_module("fuse_review_edited")
    (tmp_path / "fuse_review_edited.py").write_text(
        "def helper(x):\n    return x * 3.0\n\n\n"
        "class Edited:\n"
        "    fixed_attributes = frozenset()\n\n"
        "    def step(self, x):\n"
        "        y = helper(x)\n"
        "        return y\n")
    linecache.checkcache()
    toy = mod.Edited()
    fused, source = fuse(mod.Edited.step, toy, allowed_modules=("fuse_review_",))
    assert fused is not None and "helper(x)" in source and "3.0" not in source  # step unchanged, helper a call
    assert bits(fused(1.5)) == bits(toy.step(1.5)) == bits(3.0)


# --- the fused method's own signature ---------------------------------------------------------------

class _Signature:
    fixed_attributes = frozenset(("k",))

    def __init__(self):
        self.k = 5.0

    def step(self, x, scale=2.0, *rest, shift=1.0, **extra):
        return x * scale + shift + self.k + len(rest) + len(extra)


class _Defaults:
    fixed_attributes = frozenset(("k",))

    def __init__(self):
        self.k = 5.0

    def step(self, x, scale=2.0):
        return x * scale + self.k


class _PositionalOnlySelf:
    fixed_attributes = frozenset(("k",))

    def __init__(self):
        self.k = 5.0

    def step(self, /, x):
        return x * 2.0 + self.k


@pytest.mark.parametrize("cls, calls", [
    (_Defaults, [((3.0,), {}), ((3.0, 4.0), {})]),  # (fused before, without its default: a TypeError)
    (_Signature, [((3.0,), {}), ((3.0, 4.0), {}), ((3.0, 4.0, 9.0), {"shift": -1.0, "more": 1})]),
    (_PositionalOnlySelf, [((3.0,), {})]),
])
def test_the_fused_method_keeps_the_plain_methods_signature(cls, calls):
    """Defaults (positional and keyword-only), ``*args``, ``**kwargs`` and a positional-only self:
    the fused method is called as the plain one is."""
    for _ in range(2):  # built, then from the cache
        toy = cls()
        fused, _ = fuse(cls.step, toy, allowed_modules=(__name__,))
        assert fused is not None
        for args, kwargs in calls:
            assert bits(fused(*args, **kwargs)) == bits(toy.step(*args, **kwargs)), (args, kwargs)


# --- checked sound: the rig step on samples that raise, and on NaN and infinite samples ------------------

def test_the_fused_rig_step_raises_where_the_plain_step_raises_and_leaves_the_same_state():
    """The node turns ArithmeticError and ValueError into a NaN command, so the fused step must
    raise exactly where the plain one does (a position at a chamber's zero volume divides by
    zero) and leave the same state behind, and take NaN and infinite samples as it does.
    NaNs are compared as NaN: their sign is CPython's (its specialised float add and multiply
    give the other NaN sign than the generic ones, in the plain step as much as in the fused)."""
    import math
    import random

    from conftest import replace_path
    from runtime.config.tree import load_config
    from runtime.control.indirect import IndirectArcnn
    from runtime.control.registry import make_controller

    def canonical(values):
        return b"".join(bits(math.nan if v != v else v) for v in values)

    def state(c):
        est = c.estimator
        floats = [c.z1, c.z2, c.z3, c.alpha2, c.da_dt, c.da_dx2, c.raw_command, c.g3, c.reference_position,
                  c._p1_hat, c._p2_hat, c._b1, c._b2, est.force_error, est.flow_error, est.network_error,
                  est.x2d, est.x2f, est.x3f, est.sff, est.onef, est.x3d, est.fcf, est.fuf, est.g3xf,
                  c.spool.position, c.spool.rate, *c.signal_values(), *c.w_hat, *c.history.buf,
                  *est.force.R, *est.force.r, *est.flow.R, *est.flow.r, *est.g3hf, *est.prev_g3h]
        return canonical(floats), (c.saturated, c.history.head, est.started, c._observer_started,
                                   est.force.refused_samples, est.flow.refused_samples)

    def outcome(step, sample):
        try:
            return "value", canonical([step(*sample)])
        except Exception as exc:  # noqa: BLE001 (the type and the message are what is compared)
            return type(exc).__name__, str(exc)

    base = load_config()
    lagged = replace_path(replace_path(base, "model.spool_order", "second"), "model.sensor_latency_cycles", 2)
    configs = [base, replace_path(lagged, "controllers.arcnn.indirect.predict", "latency_and_delay"),
               replace_path(base, "controllers.arcnn.indirect.estimate_mass", False)]
    special = [0.0, -0.0, math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324]
    raised = 0
    for n, cfg in enumerate(configs):
        m = cfg.model
        zero_volume = [-m.chamber1_dead_volume_m3 / m.area1_m2, m.chamber2_dead_volume_m3 / m.area2_m2]
        for name in ("arcnn", "arc"):
            fused, plain = make_controller(cfg, name), make_controller(cfg, name)
            plain_step = types.MethodType(IndirectArcnn.step, plain)
            rng = random.Random(n)
            for c in (fused, plain):
                c.reset(0.0, 0.0)
            for k in range(400):
                t = k * cfg.loop.period_s
                if k == 200:
                    for c in (fused, plain):
                        c.notice_gap(1)
                dp = rng.gauss(0.0, 0.3 * m.supply_pressure_pa)
                sample = [t, 0.3 * math.sin(t), 0.3 * math.cos(t), 0.5 * m.supply_pressure_pa + dp,
                          0.5 * m.supply_pressure_pa - dp]
                if rng.random() < 0.1:
                    sample[rng.randrange(1, 5)] = rng.choice(special)
                if rng.random() < 0.1:
                    sample[1] = rng.choice(zero_volume)
                got, want = outcome(fused.step, sample), outcome(plain_step, sample)
                assert got == want, (name, n, k, sample)
                assert state(fused) == state(plain), (name, n, k, sample)
                raised += want[0] != "value"
    assert raised > 50  # the exceptions were exercised

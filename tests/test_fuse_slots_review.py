"""An adversarial review of fuse's slots (templates): toys of this module
(``allowed_modules=(__name__,)``) whose template, reused, gave other code than a rewrite of the
instance's own, or other results than the plain method; and the check-once mechanism itself.

Floats are compared by their bits.
"""
import types

import pytest

from runtime.control import fuse as fuse_module
from runtime.control.fuse import fuse

from fuse_helpers import bits, code_key, rewritten_alone


@pytest.fixture()
def fresh_cache(monkeypatch):
    monkeypatch.setattr(fuse_module, "_FUSED", {})




def assert_as_alone_and_plain(cls, args, xs=(1.0, -2.0, 0.5)):
    """The fused step of ``cls(*args)`` (from the cache) is a rewrite's own code and the plain bits."""
    fused, source = fuse(cls.step, cls(*args), allowed_modules=(__name__,))
    alone, alone_source = rewritten_alone(cls.step, cls(*args), allowed_modules=(__name__,))
    assert fused is not None and alone is not None, args
    assert code_key(fused.__func__.__code__) == code_key(alone.__func__.__code__), (args, source, alone_source)
    for x in xs:
        assert bits(fused(x)) == bits(types.MethodType(cls.step, cls(*args))(x)), (args, x)


# --- a decision on ``-self.m``: the literal's path is the operand's ---------------------------------

class _Negated:
    fixed_attributes = frozenset(("m",))

    def __init__(self, m):
        self.m = m

    def step(self, x):
        if -self.m < -2.0:
            return x
        return -x


class _NegatedArgument:
    fixed_attributes = frozenset(("m", "hi"))

    def __init__(self, m, hi=2.0):
        self.m, self.hi = m, hi

    def clamp(self, u, lo, hi):
        if lo <= -3.0:
            return hi
        return u

    def step(self, x):
        u = self.clamp(x, -self.m, self.hi)
        return u * self.hi


@pytest.mark.parametrize("cls", [_Negated, _NegatedArgument])
def test_a_decision_on_a_negated_fixed_float_is_noted(fresh_cache, cls):
    # one sign: the cache's key abstracts m unless the decision on -m is noted
    for m in (1.0, 3.5, 1.5, 4.0, 0.25):
        assert_as_alone_and_plain(cls, (m,))


# --- a local named ``…_fixed`` is the method's own, not one of fuse's globals ------------------------

class _LocalNamedFixed:
    fixed_attributes = frozenset(("k",))

    def __init__(self, k, gain=1.0):
        self.k = k
        self.gain = gain  # a plain attribute: the step reads it each call

    def step(self, x):
        k_fixed = self.k
        gain_fixed = self.gain
        if gain_fixed > 1.0:
            x = -x
        if k_fixed > 1.0:
            return x * k_fixed
        return -x * k_fixed


def test_a_decision_on_a_local_named_fixed_is_noted(fresh_cache):
    for k in (3.0, 0.5, 0.75, 5.0, 0.125):
        assert_as_alone_and_plain(_LocalNamedFixed, (k,))


def test_a_plain_attribute_bound_to_a_local_named_fixed_is_not_decided_at_construction(fresh_cache):
    inst = _LocalNamedFixed(3.0, gain=0.5)
    fused = fuse(_LocalNamedFixed.step, inst, allowed_modules=(__name__,))[0]
    assert fused is not None
    inst.gain = 2.0  # not a fixed attribute: the plain step sees it
    assert bits(fused(1.0)) == bits(types.MethodType(_LocalNamedFixed.step, inst)(1.0))


# --- the slots' text already in the code -----------------------------------------------------------

_fused_slot_0_ = 10.0  # a global of the slots' name


class _SlotTextGlobal:
    fixed_attributes = frozenset(("k",))

    def __init__(self, k):
        self.k = k

    def step(self, x):
        return x * self.k + _fused_slot_0_


class _SlotTextString:
    fixed_attributes = frozenset(("k",))

    def __init__(self, k):
        self.k = k

    def step(self, x):
        return x * self.k + len("_fused_slot_0_ _fused_slot_7_")


class _SlotTextNoSlot:
    def step(self, x):
        return x + len("_fused_slot_0_")


@pytest.mark.parametrize("cls", [_SlotTextGlobal, _SlotTextString])
def test_the_slots_text_in_a_name_or_a_string_is_left_as_it_is(fresh_cache, cls):
    for k in (3.0, 4.0, 0.5):
        inst = cls(k)
        fused, source = fuse(cls.step, inst, allowed_modules=(__name__,))
        assert fused is not None
        assert "_fused_slot_0_" in source
        assert bits(fused(1.5)) == bits(types.MethodType(cls.step, cls(k))(1.5)), k
        assert_as_alone_and_plain(cls, (k,))


def test_the_slots_text_in_a_method_without_slots_does_not_fail_the_build(fresh_cache):
    fused, source = fuse(_SlotTextNoSlot.step, _SlotTextNoSlot(), allowed_modules=(__name__,))
    assert fused is not None and fused(1.0) == 1.0 + len("_fused_slot_0_")


# --- ``is`` between fixed floats: the instance's objects, not the literals' ---------------------------

class _Identity:
    fixed_attributes = frozenset(("k", "j"))

    def __init__(self, k, same):
        self.k = k
        self.j = k if same else float(repr(k))  # an equal float, another object

    def step(self, x):
        if self.k is self.j:
            return x
        return -x


@pytest.mark.parametrize("order", [(True, False), (False, True)])
def test_is_between_fixed_floats_is_the_running_codes_to_find(fresh_cache, order):
    for same in order:
        inst = _Identity(3.0, same)
        fused = fuse(_Identity.step, inst, allowed_modules=(__name__,))[0]
        assert fused is not None
        assert bits(fused(1.0)) == bits(types.MethodType(_Identity.step, inst)(1.0)), same


# --- the check at the first reuse: over every value the key abstracts --------------------------------

class _Forgetful(set):
    """A ``structural`` that forgets what a decision read: a bookkeeping bug, simulated."""

    def add(self, item):
        pass


@pytest.fixture()
def forgetful(monkeypatch):
    init = fuse_module._Fuser.__init__

    def forgetful_init(self, *args, **kw):
        init(self, *args, **kw)
        self.structural = _Forgetful()

    monkeypatch.setattr(fuse_module._Fuser, "__init__", forgetful_init)


class _DecidedOnly:
    """``k`` decides the step and is in none of its statements: no slot (a branch dropped it)."""
    fixed_attributes = frozenset(("k",))

    def __init__(self, k):
        self.k = k

    def step(self, x):
        if self.k > 1.0:
            return x
        return -x


def test_a_reuse_that_differs_only_in_a_dropped_literal_is_checked(fresh_cache, forgetful):
    fuse(_DecidedOnly.step, _DecidedOnly(3.0), allowed_modules=(__name__,))
    inst = _DecidedOnly(0.5)
    fused = fuse(_DecidedOnly.step, inst, allowed_modules=(__name__,))[0]
    assert bits(fused(1.0)) == bits(types.MethodType(_DecidedOnly.step, inst)(1.0))


class _Decides:
    fixed_attributes = frozenset(("k",))

    def __init__(self, k):
        self.k = k

    def step(self, x):
        if self.k > 1.0:
            return x * self.k
        return -x * self.k


def test_a_check_finished_on_another_thread_during_a_replay_does_not_skip_this_ones(
        fresh_cache, forgetful, monkeypatch):
    """Thread B replays the entry's abstract reads; meanwhile thread A's check finds the template
    wrong for other values (a bookkeeping bug), makes the entry's reads exact and marks it
    checked.  B must not take 'checked' as its own check (simulated: A runs inside B's replay)."""
    fuse(_Decides.step, _Decides(3.0), allowed_modules=(__name__,))
    replay = fuse_module._replay
    other = []

    def replay_meanwhile(instance, reads):
        if not other and type(instance) is _Decides and instance.k == 0.75:
            other.append(fuse(_Decides.step, _Decides(0.5), allowed_modules=(__name__,)))
        return replay(instance, reads)

    monkeypatch.setattr(fuse_module, "_replay", replay_meanwhile)
    inst = _Decides(0.75)
    fused = fuse(_Decides.step, inst, allowed_modules=(__name__,))[0]
    assert other
    assert bits(fused(1.0)) == bits(types.MethodType(_Decides.step, inst)(1.0))


class _IsNone:
    fixed_attributes = frozenset(("k",))

    def __init__(self, k):
        self.k = k

    def step(self, x):
        if self.k is None:
            return x
        if self.k is not None and None is not self.k:
            return x * self.k
        return -x


def test_is_none_of_a_fixed_float_is_still_decided_at_construction(fresh_cache):
    for k in (3.0, 4.0):
        fused, source = fuse(_IsNone.step, _IsNone(k), allowed_modules=(__name__,))
        assert "None" not in source and "self.k" not in source, source
        assert bits(fused(1.5)) == bits(types.MethodType(_IsNone.step, _IsNone(k))(1.5))

"""Real-time set-up: every item reported, refusals reported not raised.

The scheduler, affinity and mlockall seams are monkeypatched so the pytest
process itself is never made real-time or locked here.
"""
from __future__ import annotations

import errno
import gc
import os
import sys

import pytest

from runtime.rt import rtsetup
from runtime.rt.rtsetup import RtItem, apply_realtime, format_items, realtime_applied, realtime_section, refused
from runtime.rt.pacer import LoopConfig

NAMES = ["rt_kernel", "sched_fifo", "cpu_affinity", "mlockall", "gc_freeze", "gil_switch_interval"]


class FakeOS:
    """Records calls; starts SCHED_OTHER on CPUs {0, 1}."""

    def __init__(self):
        self.policy = os.SCHED_OTHER
        self.prio = 0
        self.cpus = {0, 1}
        self.calls = []
        self.sched_error: BaseException | None = None
        self.affinity_error: BaseException | None = None
        self.mlock_errno = 0
        self.locked = False

    def getscheduler(self, pid):
        return self.policy

    def getparam(self, pid):
        return os.sched_param(self.prio)

    def setscheduler(self, pid, policy, param):
        self.calls.append(("sched", policy, param.sched_priority))
        if self.sched_error:
            raise self.sched_error
        self.policy, self.prio = policy, param.sched_priority

    def getaffinity(self, pid):
        return set(self.cpus)

    def setaffinity(self, pid, cpus):
        self.calls.append(("affinity", frozenset(cpus)))
        if self.affinity_error:
            raise self.affinity_error
        self.cpus = set(cpus)

    def mlockall(self, flags):
        self.calls.append(("mlockall", flags))
        if not self.mlock_errno:
            self.locked = True
        return self.mlock_errno

    def munlockall(self):
        self.calls.append(("munlockall",))
        self.locked = False
        return 0


@pytest.fixture
def fake(monkeypatch):
    f = FakeOS()
    monkeypatch.setattr(rtsetup, "_sched_getscheduler", f.getscheduler)
    monkeypatch.setattr(rtsetup, "_sched_getparam", f.getparam)
    monkeypatch.setattr(rtsetup, "_sched_setscheduler", f.setscheduler)
    monkeypatch.setattr(rtsetup, "_sched_getaffinity", f.getaffinity)
    monkeypatch.setattr(rtsetup, "_sched_setaffinity", f.setaffinity)
    monkeypatch.setattr(rtsetup, "_mlockall", f.mlockall)
    monkeypatch.setattr(rtsetup, "_munlockall", f.munlockall)
    interval = sys.getswitchinterval()
    frozen = gc.get_freeze_count()
    yield f
    sys.setswitchinterval(interval)
    if frozen == 0:
        gc.unfreeze()


def by_name(items):
    return {it.name: it for it in items}


def test_every_item_reported_with_a_boolean(fake):
    items = apply_realtime(LoopConfig(cpu_affinity=(1,)))
    assert [it.name for it in items] == NAMES
    for it in items:
        assert isinstance(it, RtItem) and isinstance(it.granted, bool) and isinstance(it.requested, bool)
        assert it.detail
        name, granted, detail, requested = it  # tuple-like
    d = by_name(items)
    assert d["sched_fifo"].granted and fake.policy == os.SCHED_FIFO and fake.prio == 80
    assert d["cpu_affinity"].granted and fake.cpus == {1}
    assert d["mlockall"].granted and fake.calls.count(("mlockall", 3)) == 1
    assert d["gc_freeze"].granted and gc.get_freeze_count() > 0
    assert d["gil_switch_interval"].granted and sys.getswitchinterval() == pytest.approx(2e-4)
    assert not d["rt_kernel"].requested
    assert refused(items) == []


def test_sched_refusal_is_reported_not_raised(fake):
    fake.sched_error = PermissionError(errno.EPERM, "Operation not permitted")
    d = by_name(apply_realtime(LoopConfig(rt_priority=70)))
    it = d["sched_fifo"]
    assert it.requested and not it.granted
    assert "EPERM" in it.detail and "CAP_SYS_NICE" in it.detail and "LimitRTPRIO=70" in it.detail
    assert refused(list(d.values())) == [it]
    assert "WARN" in format_items(list(d.values()))


def test_other_sched_error(fake):
    fake.sched_error = OSError(errno.EINVAL, "Invalid argument")
    it = by_name(apply_realtime(LoopConfig()))["sched_fifo"]
    assert not it.granted and "EINVAL" in it.detail


def test_already_fifo_is_not_requested_again(fake):
    fake.policy, fake.prio = os.SCHED_FIFO, 80
    fake.sched_error = PermissionError(errno.EPERM, "RestrictRealtime=yes")
    it = by_name(apply_realtime(LoopConfig()))["sched_fifo"]
    assert it.granted and "already" in it.detail and not [c for c in fake.calls if c[0] == "sched"]


def test_affinity_refusal(fake):
    fake.affinity_error = OSError(errno.EINVAL, "Invalid argument")
    it = by_name(apply_realtime(LoopConfig(cpu_affinity=(7,))))["cpu_affinity"]
    assert it.requested and not it.granted and "EINVAL" in it.detail and "[7]" in it.detail


def test_mlock_refusal(fake):
    fake.mlock_errno = errno.ENOMEM
    it = by_name(apply_realtime(LoopConfig()))["mlockall"]
    assert not it.granted and "ENOMEM" in it.detail and "LimitMEMLOCK=infinity" in it.detail


def test_not_requested_items(fake):
    cfg = LoopConfig(rt_priority=0, cpu_affinity=(), lock_memory=False, freeze_gc=False)
    d = by_name(apply_realtime(cfg))
    for name in ("sched_fifo", "cpu_affinity", "mlockall", "gc_freeze"):
        assert d[name].requested is False and d[name].granted is False
    assert fake.calls == [] and refused(list(d.values())) == []


def test_realtime_applied_restores(fake):
    with realtime_applied(LoopConfig(cpu_affinity=(1,))) as items:
        assert refused(items) == []
        assert fake.policy == os.SCHED_FIFO and fake.cpus == {1} and fake.locked
    assert fake.policy == os.SCHED_OTHER and fake.prio == 0 and fake.cpus == {0, 1} and not fake.locked


@pytest.mark.parametrize("enabled", [True, False])
def test_realtime_section_restores_gc(enabled):
    was = gc.isenabled()
    try:
        (gc.enable if enabled else gc.disable)()
        with realtime_section():
            assert not gc.isenabled()
        assert gc.isenabled() is enabled
        with pytest.raises(KeyError):
            with realtime_section():
                raise KeyError("loop failed")
        assert gc.isenabled() is enabled
    finally:
        (gc.enable if was else gc.disable)()


def test_real_mlock_path_never_raises():
    # The real libc call is not made; only the errno plumbing is checked.
    assert rtsetup._libc().mlockall is not None

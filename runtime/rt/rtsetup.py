"""Real-time set-up of the loop thread: scheduling, affinity, memory, GC, GIL.

:func:`apply_realtime` asks for everything :class:`~runtime.rt.pacer.LoopConfig`
requests and *reports* what was granted — it never raises for a refusal, so
an unprivileged run (a laptop, CI) works and warns.  Call it **from the loop
thread** before the loop starts: on Linux ``sched_setscheduler(0, …)`` and
``sched_setaffinity(0, …)`` act on the calling thread only (threads started
afterwards inherit the settings, which is why :class:`~runtime.rt.pacer.Housekeeping`
demotes itself back to SCHED_OTHER).

Items, in order (``RtItem.name``):

``rt_kernel``            informational: PREEMPT_RT or not, RT throttling budget.
``sched_fifo``           ``SCHED_FIFO`` at ``rt_priority`` (0 = not requested).
``cpu_affinity``         pin the thread to ``cpu_affinity`` (empty = not requested).
``mlockall``             ``mlockall(MCL_CURRENT | MCL_FUTURE)`` via ctypes on libc.
``gc_freeze``            ``gc.collect(); gc.freeze()``: the start-up heap moves to
                         the permanent generation, so later collections (if any)
                         do not traverse it.
``gil_switch_interval``  ``sys.setswitchinterval``: the longest the loop thread
                         waits for the GIL held by another thread.

While the loop runs, wrap it in :func:`realtime_section` (``gc.disable()``,
restored on exit).  With the collector disabled the loop must not create
reference cycles; watch ``gc.get_count()`` from housekeeping.

Privileges: SCHED_FIFO needs ``CAP_SYS_NICE`` or ``RLIMIT_RTPRIO >= priority``
(systemd ``LimitRTPRIO=``, PAM ``limits.conf`` ``rtprio``); ``mlockall`` needs
``CAP_IPC_LOCK`` or ``RLIMIT_MEMLOCK`` large enough (``LimitMEMLOCK=infinity``).
Note that ``MCL_FUTURE`` also locks every later thread stack in full
(``threading.stack_size()`` or ``ulimit -s``, 8 MiB by default).
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import gc
import os
import sys
from collections.abc import Iterator
from typing import NamedTuple

from runtime.rt.pacer import LoopConfig

__all__ = [
    "RtItem",
    "apply_realtime",
    "realtime_applied",
    "realtime_section",
    "refused",
    "format_items",
    "RtState",
    "capture_state",
    "restore_state",
]

MCL_CURRENT = 1
MCL_FUTURE = 2


class RtItem(NamedTuple):
    """One line of the real-time report."""

    name: str
    granted: bool
    detail: str
    requested: bool = True


# Seams for tests (monkeypatch these, not os/gc themselves).
_sched_getscheduler = getattr(os, "sched_getscheduler", None)
_sched_getparam = getattr(os, "sched_getparam", None)
_sched_setscheduler = getattr(os, "sched_setscheduler", None)
_sched_getaffinity = getattr(os, "sched_getaffinity", None)
_sched_setaffinity = getattr(os, "sched_setaffinity", None)


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)


def _mlockall(flags: int) -> int:
    """Return 0 or an errno value."""
    libc = _libc()
    if libc.mlockall(ctypes.c_int(flags)) != 0:
        return ctypes.get_errno() or errno.EPERM
    return 0


def _munlockall() -> int:
    libc = _libc()
    if libc.munlockall() != 0:
        return ctypes.get_errno() or errno.EPERM
    return 0


def _rlimit(name: str) -> str:
    try:
        import resource

        soft, hard = resource.getrlimit(getattr(resource, name))
    except (ImportError, AttributeError, OSError, ValueError):
        return "unknown"

    def fmt(v: int) -> str:
        return "unlimited" if v == resource.RLIM_INFINITY else str(v)

    return f"{fmt(soft)}/{fmt(hard)}"


def _read(path: str) -> str | None:
    try:
        with open(path) as f:
            return f.read().strip()
    except OSError:
        return None


def _policy_name(policy: int) -> str:
    for name in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH", "SCHED_IDLE"):
        if getattr(os, name, None) == policy:
            return name
    return f"policy {policy}"


def _kernel_item() -> RtItem:
    rt = _read("/sys/kernel/realtime") == "1"
    release = os.uname().release
    runtime_us = _read("/proc/sys/kernel/sched_rt_runtime_us")
    period_us = _read("/proc/sys/kernel/sched_rt_period_us")
    throttle = (
        f"; RT throttling {runtime_us}/{period_us} µs" if runtime_us and period_us else ""
    )
    kind = "PREEMPT_RT" if rt else "not PREEMPT_RT (expect larger worst-case latency)"
    return RtItem("rt_kernel", rt, f"kernel {release}, {kind}{throttle}", requested=False)


def _sched_item(prio: int) -> RtItem:
    if _sched_setscheduler is None or not hasattr(os, "SCHED_FIFO"):
        return RtItem("sched_fifo", False, "not supported on this platform", prio > 0)
    try:
        cur_policy = _sched_getscheduler(0)
        cur_prio = _sched_getparam(0).sched_priority
    except OSError as exc:
        cur_policy, cur_prio = None, 0
        current = f"current policy unknown ({exc.strerror})"
    else:
        current = f"{_policy_name(cur_policy)} priority {cur_prio}"
    if prio == 0:
        return RtItem("sched_fifo", False, f"not requested (rt_priority=0); {current}", False)
    if cur_policy == os.SCHED_FIFO and cur_prio == prio:
        # Already set, e.g. by the unit's CPUSchedulingPolicy=/CPUSchedulingPriority=;
        # not calling sched_setscheduler keeps RestrictRealtime=yes possible.
        return RtItem("sched_fifo", True, f"already SCHED_FIFO priority {prio} (inherited)")
    try:
        _sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except PermissionError:
        return RtItem(
            "sched_fifo",
            False,
            f"refused (EPERM): needs CAP_SYS_NICE or RLIMIT_RTPRIO >= {prio} "
            f"(systemd LimitRTPRIO={prio}..99, limits.conf 'rtprio'; now {_rlimit('RLIMIT_RTPRIO')}), "
            f"and no RestrictRealtime=yes; or the cgroup has no RT budget; staying {current}",
        )
    except OSError as exc:
        return RtItem("sched_fifo", False, f"refused ({errno.errorcode.get(exc.errno, exc.errno)}: {exc.strerror}); staying {current}")
    return RtItem("sched_fifo", True, f"SCHED_FIFO priority {prio} (was {current})")


def _affinity_item(cpus: tuple[int, ...]) -> RtItem:
    if _sched_setaffinity is None:
        return RtItem("cpu_affinity", False, "not supported on this platform", bool(cpus))
    try:
        current = sorted(_sched_getaffinity(0))
    except OSError:
        current = []
    if not cpus:
        return RtItem("cpu_affinity", False, f"not requested; allowed CPUs {current}", False)
    try:
        _sched_setaffinity(0, set(cpus))
    except PermissionError:
        return RtItem("cpu_affinity", False, f"refused (EPERM) pinning to {list(cpus)}; allowed CPUs {current}")
    except OSError as exc:
        hint = " (CPU not online or outside the cpuset / unit CPUAffinity=)" if exc.errno == errno.EINVAL else ""
        return RtItem(
            "cpu_affinity", False,
            f"refused ({errno.errorcode.get(exc.errno, exc.errno)}){hint} pinning to {list(cpus)}; allowed CPUs {current}",
        )
    return RtItem("cpu_affinity", True, f"pinned to CPUs {sorted(cpus)} (was {current})")


def _mlock_item(lock: bool) -> RtItem:
    if not lock:
        return RtItem("mlockall", False, "not requested (lock_memory=false)", False)
    try:
        err = _mlockall(MCL_CURRENT | MCL_FUTURE)
    except (OSError, AttributeError) as exc:  # no libc / no symbol
        return RtItem("mlockall", False, f"unavailable: {exc}")
    if err == 0:
        return RtItem("mlockall", True, "MCL_CURRENT|MCL_FUTURE: no page faults to disk for this process")
    name = errno.errorcode.get(err, str(err))
    return RtItem(
        "mlockall", False,
        f"refused ({name}): needs CAP_IPC_LOCK or RLIMIT_MEMLOCK=unlimited "
        f"(systemd LimitMEMLOCK=infinity, limits.conf 'memlock'; now {_rlimit('RLIMIT_MEMLOCK')} bytes)",
    )


def _gc_item(freeze: bool) -> RtItem:
    if not freeze:
        return RtItem("gc_freeze", False, "not requested (freeze_gc=false)", False)
    gc.collect()
    gc.freeze()
    return RtItem("gc_freeze", True, f"{gc.get_freeze_count()} start-up objects moved to the permanent generation")


def _gil_item(interval_s: float) -> RtItem:
    old = sys.getswitchinterval()
    sys.setswitchinterval(interval_s)
    return RtItem(
        "gil_switch_interval", True,
        f"{sys.getswitchinterval() * 1e6:.0f} µs (was {old * 1e6:.0f} µs)",
    )


def apply_realtime(cfg: LoopConfig) -> list[RtItem]:
    """Request the real-time set-up of ``cfg`` for the calling thread; report each item.

    Never raises for a refusal; see :func:`refused` and :func:`format_items`.
    """
    return [
        _kernel_item(),
        _sched_item(cfg.rt_priority),
        _affinity_item(tuple(cfg.cpu_affinity)),
        _mlock_item(cfg.lock_memory),
        _gc_item(cfg.freeze_gc),
        _gil_item(cfg.gil_switch_interval_s),
    ]


def refused(items: list[RtItem]) -> list[RtItem]:
    """Items that were requested but not granted (the ones to warn about)."""
    return [it for it in items if it.requested and not it.granted]


def format_items(items: list[RtItem]) -> str:
    lines = []
    for it in items:
        mark = "ok  " if it.granted else ("WARN" if it.requested else "--  ")
        lines.append(f"  [{mark}] {it.name:<20} {it.detail}")
    return "\n".join(lines)


# --------------------------------------------------------------------------- sections
@contextlib.contextmanager
def realtime_section() -> Iterator[None]:
    """Disable the cyclic garbage collector while the loop runs; restore on exit."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


class RtState(NamedTuple):
    policy: int | None
    priority: int
    affinity: frozenset[int] | None
    switch_interval: float
    gc_frozen: int


def capture_state() -> RtState:
    """What :func:`restore_state` puts back (for tools that run then continue)."""
    policy = prio = None
    try:
        if _sched_getscheduler is not None:
            policy = _sched_getscheduler(0)
            prio = _sched_getparam(0).sched_priority
    except OSError:
        policy = None
    try:
        aff = frozenset(_sched_getaffinity(0)) if _sched_getaffinity is not None else None
    except OSError:
        aff = None
    return RtState(policy, prio or 0, aff, sys.getswitchinterval(), gc.get_freeze_count())


def restore_state(state: RtState, items: list[RtItem]) -> None:
    """Undo what ``items`` report as granted, back to ``state`` (best effort)."""
    granted = {it.name for it in items if it.granted and it.requested}
    with contextlib.suppress(OSError, TypeError):
        if "sched_fifo" in granted and state.policy is not None and _sched_setscheduler is not None:
            _sched_setscheduler(0, state.policy, os.sched_param(state.priority))
    with contextlib.suppress(OSError, TypeError):
        if "cpu_affinity" in granted and state.affinity and _sched_setaffinity is not None:
            _sched_setaffinity(0, state.affinity)
    if "mlockall" in granted:
        with contextlib.suppress(OSError, AttributeError):
            _munlockall()
    if "gc_freeze" in granted and state.gc_frozen == 0:
        gc.unfreeze()
    sys.setswitchinterval(state.switch_interval)


@contextlib.contextmanager
def realtime_applied(cfg: LoopConfig) -> Iterator[list[RtItem]]:
    """``apply_realtime`` for the duration of a ``with`` block, then restore.

    For tools such as the latency test and benchmarks that run inside a
    longer-lived process (pytest, a shell); the daemon just calls
    :func:`apply_realtime` once and never restores.
    """
    state = capture_state()
    items = apply_realtime(cfg)
    try:
        yield items
    finally:
        restore_state(state, items)

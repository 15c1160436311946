"""The sd_notify(3) datagram protocol, without libsystemd.

systemd passes ``NOTIFY_SOCKET`` (a filesystem path, or a Linux abstract
socket name written with a leading ``@``) to a ``Type=notify`` service; the
service sends newline-separated ``KEY=VALUE`` assignments in one AF_UNIX
SOCK_DGRAM datagram per call (``READY=1``, ``STATUS=…``, ``STOPPING=1``,
``WATCHDOG=1``).  The kernel attaches the sender's credentials; with
``NotifyAccess=main`` only the main process may send — any thread of it is
fine.

Without ``NOTIFY_SOCKET`` (a shell start) every call is a silent no-op.
``notify`` never raises: the socket is non-blocking and a failed send is
counted (``failures``, ``last_error``).  Address forms other than a path or
``@name`` (e.g. ``vsock:`` from newer systemd) disable the notifier and are
reported in ``disabled_reason``.

:class:`WatchdogFeeder` is the policy that makes the watchdog mean "the loop
is alive": the housekeeping thread calls ``maybe_kick(pacer.cycle)`` and
``WATCHDOG=1`` is sent only when the loop's cycle counter advanced since the
last call and the loop reports healthy.  A stalled or dead loop, or a dead
housekeeping thread, therefore stops the kicks and systemd restarts the
service after ``WatchdogSec=``.  Call it at least twice per watchdog interval
(:meth:`WatchdogFeeder.recommended_interval_s`).
"""
from __future__ import annotations

import os
import socket
from collections.abc import Mapping

__all__ = ["Notifier", "WatchdogFeeder", "watchdog_interval_s"]


def _address(value: str) -> str | bytes | None:
    if not value:
        return None
    if value.startswith("@"):
        return b"\0" + os.fsencode(value[1:])
    if value.startswith("/"):
        return value
    return None


class Notifier:
    """Sends sd_notify datagrams to one address (``None``: disabled no-op)."""

    def __init__(self, address: str | bytes | None, *, disabled_reason: str | None = None):
        self.address = address
        self.sent = 0
        self.failures = 0
        self.last_error: str | None = None
        self.disabled_reason = disabled_reason if address is None else None
        self._sock: socket.socket | None = None
        if address is not None:
            try:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
            except OSError as exc:
                self.address = None
                self.disabled_reason = f"cannot create AF_UNIX socket: {exc}"

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None, *, unset: bool = False) -> "Notifier":
        """Read ``NOTIFY_SOCKET``; with ``unset`` remove it (children do not inherit it)."""
        env = os.environ if environ is None else environ
        value = env.get("NOTIFY_SOCKET", "")
        if unset and environ is None:
            os.environ.pop("NOTIFY_SOCKET", None)
        if not value:
            return cls(None, disabled_reason="NOTIFY_SOCKET not set (not started by systemd Type=notify)")
        addr = _address(value)
        if addr is None:
            return cls(None, disabled_reason=f"unsupported NOTIFY_SOCKET address {value!r}")
        return cls(addr)

    @property
    def enabled(self) -> bool:
        return self.address is not None and self._sock is not None

    def notify(self, *lines: str) -> bool:
        """Send ``lines`` as one datagram; ``True`` if sent.  Never raises."""
        sock = self._sock
        if sock is None or not lines:
            return False
        try:
            data = "\n".join(lines).encode("utf-8", "replace")
            sock.sendto(data, self.address)
        except (OSError, ValueError, TypeError) as exc:
            self.failures += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            return False
        self.sent += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        lines = ["READY=1"]
        if status:
            lines.append(f"STATUS={_one_line(status)}")
        return self.notify(*lines)

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={_one_line(text)}")

    def stopping(self, status: str | None = None) -> bool:
        lines = ["STOPPING=1"]
        if status:
            lines.append(f"STATUS={_one_line(status)}")
        return self.notify(*lines)

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def watchdog_trigger(self) -> bool:
        """Ask systemd to act as if the watchdog expired now (systemd >= 243)."""
        return self.notify("WATCHDOG=trigger")

    def extend_timeout(self, seconds: float) -> bool:
        """Extend the current start/stop timeout (``EXTEND_TIMEOUT_USEC``)."""
        return self.notify(f"EXTEND_TIMEOUT_USEC={int(seconds * 1e6)}")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> "Notifier":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def watchdog_interval_s(environ: Mapping[str, str] | None = None, pid: int | None = None) -> float | None:
    """The watchdog timeout from ``WATCHDOG_USEC`` (``None`` if off or meant for another PID).

    Like ``sd_watchdog_enabled()``: when ``WATCHDOG_PID`` is set it must be
    this process's PID.  Kick at least twice per interval.
    """
    env = os.environ if environ is None else environ
    usec = env.get("WATCHDOG_USEC", "")
    try:
        value = int(usec)
    except ValueError:
        return None
    if value <= 0:
        return None
    wd_pid = env.get("WATCHDOG_PID", "")
    if wd_pid:
        try:
            if int(wd_pid) != (os.getpid() if pid is None else pid):
                return None
        except ValueError:
            return None
    return value / 1e6


class WatchdogFeeder:
    """Sends ``WATCHDOG=1`` only while the loop is provably alive.

    ``maybe_kick(heartbeat, healthy)`` kicks when ``heartbeat`` (the loop's
    cycle counter, e.g. ``Pacer.cycle``) advanced by at least ``min_advance``
    since the previous call **and** ``healthy`` is true.  Pass
    ``healthy=False`` for conditions a restart should cure (e.g. the loop
    thread died); a latched-but-safe fault may keep feeding so that the
    service stays up and reports it — that is the caller's choice.
    """

    def __init__(
        self,
        notifier: Notifier,
        interval_s: float | None = None,
        *,
        initial_heartbeat: int = 0,
        min_advance: int = 1,
        environ: Mapping[str, str] | None = None,
    ):
        self.notifier = notifier
        self.interval_s = watchdog_interval_s(environ) if interval_s is None else interval_s
        self.min_advance = max(1, int(min_advance))
        self._last = int(initial_heartbeat)
        self.kicks = 0
        self.withheld = 0
        self.last_reason = "no call yet"

    @property
    def enabled(self) -> bool:
        return self.notifier.enabled and self.interval_s is not None

    def recommended_interval_s(self, default: float = 1.0) -> float:
        """How often to call :meth:`maybe_kick`: ``min(default, interval/2)``."""
        return default if self.interval_s is None else min(default, self.interval_s / 2.0)

    def maybe_kick(self, heartbeat: int, healthy: bool = True) -> bool:
        advanced = heartbeat - self._last >= self.min_advance
        if advanced:
            self._last = heartbeat
        if not advanced:
            self.withheld += 1
            self.last_reason = f"loop heartbeat did not advance (still {heartbeat})"
            return False
        if not healthy:
            self.withheld += 1
            self.last_reason = "loop reports unhealthy"
            return False
        if not self.enabled:
            self.last_reason = "watchdog not enabled (no NOTIFY_SOCKET or WATCHDOG_USEC)"
            return False
        sent = self.notifier.watchdog()
        if sent:
            self.kicks += 1
            self.last_reason = "kicked"
        else:
            self.last_reason = f"send failed: {self.notifier.last_error}"
        return sent

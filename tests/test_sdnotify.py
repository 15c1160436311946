"""sd_notify datagrams on fake NOTIFY_SOCKETs (a path and an abstract name)."""
from __future__ import annotations

import os
import socket
import uuid

import pytest

from runtime.rt.sdnotify import Notifier, WatchdogFeeder, watchdog_interval_s


@pytest.fixture
def path_socket(tmp_path):
    path = str(tmp_path / "notify")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    s.settimeout(5.0)
    yield path, s
    s.close()


@pytest.fixture
def abstract_socket():
    name = f"arcnn-hil-test-{uuid.uuid4().hex}"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind("\0" + name)
    s.settimeout(5.0)
    yield "@" + name, s
    s.close()


def drain(sock):
    sock.settimeout(0)
    out = []
    while True:
        try:
            out.append(sock.recv(4096))
        except BlockingIOError:
            return out


def test_messages_arrive_on_a_path_socket(path_socket):
    path, rx = path_socket
    with Notifier.from_env({"NOTIFY_SOCKET": path}) as n:
        assert n.enabled
        assert n.ready("loop running at 1000 Hz")
        assert rx.recv(4096) == b"READY=1\nSTATUS=loop running at 1000 Hz"
        assert n.status("cycles 10\nmissed 0")  # newlines cannot break the protocol
        assert rx.recv(4096) == b"STATUS=cycles 10 missed 0"
        assert n.watchdog() and rx.recv(4096) == b"WATCHDOG=1"
        assert n.stopping() and rx.recv(4096) == b"STOPPING=1"
        assert n.notify("A=1", "B=2") and rx.recv(4096) == b"A=1\nB=2"
        assert n.sent == 5 and n.failures == 0


def test_messages_arrive_on_an_abstract_socket(abstract_socket):
    name, rx = abstract_socket
    n = Notifier.from_env({"NOTIFY_SOCKET": name})
    assert n.enabled and n.address.startswith(b"\0")
    assert n.ready()
    assert rx.recv(4096) == b"READY=1"
    assert n.extend_timeout(1.5) and rx.recv(4096) == b"EXTEND_TIMEOUT_USEC=1500000"
    n.close()
    assert not n.notify("X=1")


def test_no_notify_socket_is_a_silent_noop():
    n = Notifier.from_env({})
    assert not n.enabled and "NOTIFY_SOCKET not set" in n.disabled_reason
    assert n.ready() is False and n.watchdog() is False and n.notify("X=1") is False
    assert n.failures == 0 and n.sent == 0


def test_unsupported_address_disables():
    n = Notifier.from_env({"NOTIFY_SOCKET": "vsock:2:1234"})
    assert not n.enabled and "unsupported" in n.disabled_reason


def test_send_failure_is_counted_not_raised(tmp_path):
    n = Notifier(str(tmp_path / "nobody-listens"))
    assert n.notify("READY=1") is False
    assert n.failures == 1 and "FileNotFoundError" in n.last_error


def test_full_receiver_does_not_block(path_socket):
    path, rx = path_socket
    n = Notifier(path)
    for _ in range(100_000):  # nobody reads: the queue fills, sends fail fast
        if not n.notify("WATCHDOG=1"):
            break
    assert n.failures >= 1 and "BlockingIOError" in n.last_error
    drain(rx)


def test_from_env_unset(monkeypatch, path_socket):
    path, _ = path_socket
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    n = Notifier.from_env(unset=True)
    assert n.enabled and "NOTIFY_SOCKET" not in os.environ


@pytest.mark.parametrize(
    "env, expected",
    [
        ({}, None),
        ({"WATCHDOG_USEC": "2000000"}, 2.0),
        ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())}, 2.0),
        ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "1"}, None),
        ({"WATCHDOG_USEC": "0"}, None),
        ({"WATCHDOG_USEC": "soon"}, None),
        ({"WATCHDOG_USEC": "500000", "WATCHDOG_PID": "x"}, None),
    ],
)
def test_watchdog_interval(env, expected):
    assert watchdog_interval_s(env) == expected


def test_feeder_kicks_only_while_the_loop_advances(path_socket):
    path, rx = path_socket
    env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())}
    feeder = WatchdogFeeder(Notifier.from_env(env), environ=env)
    assert feeder.enabled and feeder.interval_s == 2.0 and feeder.recommended_interval_s() == 1.0

    kicks = [feeder.maybe_kick(c) for c in (1000, 2000, 3000)]
    assert kicks == [True, True, True]
    assert drain(rx) == [b"WATCHDOG=1"] * 3

    # the loop stalls: the counter stops, so do the kicks
    assert [feeder.maybe_kick(3000) for _ in range(3)] == [False] * 3
    assert "did not advance" in feeder.last_reason and drain(rx) == []

    # it resumes, but reports unhealthy: still no kick
    assert feeder.maybe_kick(3500, healthy=False) is False and "unhealthy" in feeder.last_reason
    assert feeder.maybe_kick(4000) is True
    assert drain(rx) == [b"WATCHDOG=1"]
    assert feeder.kicks == 4 and feeder.withheld == 4


def test_feeder_without_watchdog_is_noop(path_socket):
    path, rx = path_socket
    feeder = WatchdogFeeder(Notifier(path), environ={})
    assert not feeder.enabled and feeder.recommended_interval_s(1.0) == 1.0
    assert feeder.maybe_kick(10) is False and "not enabled" in feeder.last_reason
    assert drain(rx) == []


def test_feeder_min_advance():
    feeder = WatchdogFeeder(Notifier(None), interval_s=1.0, min_advance=100)
    assert feeder.recommended_interval_s() == 0.5
    feeder.maybe_kick(50)
    assert "did not advance" in feeder.last_reason
    feeder.maybe_kick(150)
    assert "not enabled" in feeder.last_reason  # advanced; no socket to send to

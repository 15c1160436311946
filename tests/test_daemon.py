"""The daemon as a process: sd_notify protocol on a fake NOTIFY_SOCKET, exit status, summary."""
import json
import os
import socket
import subprocess
import sys
import time

import pytest


@pytest.fixture
def notify_socket(tmp_path):
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(0.2)
    yield path, sock
    sock.close()


def drain(sock, deadline):
    msgs = []
    while time.monotonic() < deadline:
        try:
            msgs.append(sock.recv(4096).decode())
        except socket.timeout:
            continue
    return msgs


def test_run_speaks_sd_notify_and_exits_cleanly(notify_socket):
    path, sock = notify_socket
    env = dict(os.environ, NOTIFY_SOCKET=path, WATCHDOG_USEC="2000000", WATCHDOG_PID=str(0))
    env.pop("WATCHDOG_PID")
    proc = subprocess.Popen([sys.executable, "-m", "runtime.cli", "run", "--duration-s", "3", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    msgs = drain(sock, time.monotonic() + 6.0)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    lines = [line for m in msgs for line in m.splitlines()]
    assert any(line == "READY=1" for line in lines)
    assert any(line.startswith("STATUS=") for line in lines)
    assert any(line == "WATCHDOG=1" for line in lines)
    assert lines.index("READY=1") < max(i for i, l in enumerate(lines) if l == "WATCHDOG=1")
    assert "STOPPING=1" in lines
    summary = json.loads(out)
    assert summary["schema"] == "arcnn-hil.control-summary/1"
    # This VM's host stalls it for 50-300 ms now and then; over such a stall
    # the emulated axis moves on a held, then centred, valve and the tracking
    # limit may trip, as it would on a rig.  Only a recorded stall excuses it.
    if summary["fault"] != "NONE":
        assert summary["fault"] == "TRACKING_ERROR", summary["fault"]
        assert summary["loop"]["longest_stall_us"] > 10_000
    else:
        assert summary["armed_cycles"] > 1000
    assert summary["frames_lost"] == 0
    assert "realtime:" in err  # each real-time item reported as granted or refused

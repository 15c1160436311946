"""Two processes over python-can's udp_multicast, inside a private network namespace.

Never run udp_multicast outside a namespace the test made: the frames are IP
multicast.  tests/netns.py makes the namespace (only ``lo``, with a route for
224.0.0.0/4) and starts both processes in it.
"""
from __future__ import annotations

import json
import os
import sys
import textwrap

import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from netns import netns_available, run_in_netns  # noqa: E402

N_PINGPONG = 1000
N_STREAM = 1000
GROUP = "239.74.163.2"  # python-can's IPv4 default group; the IPv6 default does not deliver on lo

COMMON = textwrap.dedent(f"""
    import json, os, sys, time
    from drivers.bus import BusConfig, open_link
    from drivers.e2e import E2EChecker, is_accepted
    from runtime.frames import load_frames

    READY = sys.argv[1]
    layout = load_frames()
    pos, vlv = layout["position"], layout["valve"]
    cfg = BusConfig(interface="udp_multicast", channel="{GROUP}", send_timeout_s=0.1)
""")

EMULATOR = COMMON + textwrap.dedent(f"""
    chk = E2EChecker.for_codec(vlv)
    with open_link(cfg, rx_ids=[vlv.can_id]) as link:
        open(READY, "w").close()
        answered = bad = 0
        deadline = time.monotonic() + 20
        while answered < {N_PINGPONG} and time.monotonic() < deadline:
            frame = link.recv(0.5)
            if frame is None:
                continue
            can_id, data, t_rx = frame
            if can_id != vlv.can_id or not is_accepted(chk.check(data, t_rx)):
                bad += 1
                continue
            command, enable = vlv.decode(data)
            link.send(pos.can_id, pos.encode((command / 10, enable), answered))
            answered += 1
        # streaming phase: paced, the controller counts with its E2E checker
        sent = 0
        for k in range({N_STREAM}):
            sent += link.send(pos.can_id, pos.encode((k * 1e-5, 0.0), {N_PINGPONG} + k))
            time.sleep(0.0002)
        print(json.dumps({{"answered": answered, "bad": bad, "sent": sent, "stats": link.stats(),
                           "e2e": chk.stats()}}))
""")

CONTROLLER = COMMON + textwrap.dedent(f"""
    t_end = time.monotonic() + 10
    while not os.path.exists(READY):
        if time.monotonic() > t_end:
            sys.exit("emulator never became ready")
        time.sleep(0.01)
    chk = E2EChecker.for_codec(pos)
    with open_link(cfg, rx_ids=[pos.can_id]) as link:
        missing = 0
        wrong = 0
        for k in range({N_PINGPONG}):
            link.send(vlv.can_id, vlv.encode((k * 1e-3, 1), k))
            frame = link.recv(1.0)
            if frame is None:
                missing += 1
                continue
            can_id, data, t_rx = frame
            if can_id != pos.can_id or not is_accepted(chk.check(data, t_rx)):
                wrong += 1
            elif abs(pos.decode(data)[0] - k * 1e-4) > 1e-6:
                wrong += 1
        streamed = 0
        while streamed < {N_STREAM}:
            frame = link.recv(1.0)
            if frame is None:
                break
            if is_accepted(chk.check(frame[1], frame[2])):
                streamed += 1
        print(json.dumps({{"missing": missing, "wrong": wrong, "streamed": streamed,
                           "stats": link.stats(), "e2e": chk.stats()}}))
""")


@pytest.fixture(scope="module")
def namespace():
    pytest.importorskip("msgpack", reason="udp_multicast needs msgpack (python-can[multicast] extra) - not installed")
    ok, why = netns_available()
    if not ok:
        pytest.skip(why)


def test_helper_runs_commands_concurrently_in_one_private_namespace(namespace):
    # Each probe prints its CLOCK_MONOTONIC (system-wide) interval: the two
    # intervals overlap when the helper runs them at the same time.
    probe = ("import os, socket, time; t0 = time.monotonic(); time.sleep(0.5); "
             "print(sorted(n for _, n in socket.if_nameindex()), os.readlink('/proc/self/ns/net'), "
             "t0, time.monotonic())")
    a, b = run_in_netns([[sys.executable, "-c", probe]] * 2, timeout_s=10)
    assert a.returncode == b.returncode == 0, (a.stderr, b.stderr)
    (*a_ns, a0, a1), (*b_ns, b0, b1) = a.stdout.split(), b.stdout.split()
    assert a_ns == b_ns                       # the same namespace ...
    assert a.stdout.startswith("['lo']")      # ... with nothing but lo ...
    assert os.readlink("/proc/self/ns/net") not in a.stdout  # ... and not ours
    assert float(a0) < float(b1) and float(b0) < float(a1)  # both slept at the same time
    slow, = run_in_netns([[sys.executable, "-c", "import time; time.sleep(30)"]], timeout_s=0.5)
    assert slow.returncode == -9 and "killed after timeout" in slow.stderr


def test_udp_multicast_two_processes_lose_nothing(namespace, tmp_path):
    emu, ctl = tmp_path / "emulator.py", tmp_path / "controller.py"
    emu.write_text(EMULATOR)
    ctl.write_text(CONTROLLER)
    ready = str(tmp_path / "ready")
    r_emu, r_ctl = run_in_netns(
        [[sys.executable, str(emu), ready], [sys.executable, str(ctl), ready]], timeout_s=40)
    assert r_emu.returncode == 0, r_emu.stderr
    assert r_ctl.returncode == 0, r_ctl.stderr
    e, c = json.loads(r_emu.stdout), json.loads(r_ctl.stdout)
    assert e["answered"] == N_PINGPONG and e["bad"] == 0 and e["sent"] == N_STREAM
    assert e["e2e"]["accepted"] == N_PINGPONG and e["e2e"]["lost"] == 0
    assert c["missing"] == 0 and c["wrong"] == 0, c
    assert c["streamed"] == N_STREAM, c
    assert c["e2e"]["lost"] == 0 and c["e2e"]["crc_errors"] == 0 and c["e2e"]["counter_errors"] == 0
    assert c["stats"]["tx_errors"] == 0 and e["stats"]["tx_errors"] == 0

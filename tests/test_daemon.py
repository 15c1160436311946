"""The daemon as a process: sd_notify protocol on a fake NOTIFY_SOCKET, exit status, summary."""
import json
import math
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


@pytest.mark.slow  # a few seconds of real time; runs in the README's slow pass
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
    assert summary["controller_errors"] == 0 and summary["controller_error"] is None
    assert "realtime:" in err  # each real-time item reported as granted or refused


def test_watchdog_stops_while_the_loop_stalls(notify_socket, monkeypatch):
    """The housekeeping thread keeps running, but WATCHDOG=1 stops with the loop."""
    import dataclasses
    import threading

    from drivers.bus import open_link
    from runtime.config.tree import load_config
    from runtime.rt.daemon import ControlLoop
    from runtime.rt.sdnotify import Notifier
    from plant_emulator.node import build_emulator
    from runtime.frames import controller_rx_ids, emulator_rx_ids, layout_for

    import gc

    path, sock = notify_socket
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    monkeypatch.setenv("WATCHDOG_USEC", "400000")  # kick every ~0.2 s
    # The daemon's real-time set-up is process-wide (GIL switch interval) and a
    # daemon never undoes it; this test runs it inside pytest, so it does.
    switch_interval, gc_enabled = sys.getswitchinterval(), gc.isenabled()
    cfg = load_config()
    bus = dataclasses.replace(cfg.bus, channel=f"wd-{os.getpid()}")
    cfg = dataclasses.replace(cfg, bus=bus, supervisor=dataclasses.replace(cfg.supervisor, auto_enable=True))
    layout = layout_for(cfg)
    emu_link = open_link(bus, rx_ids=emulator_rx_ids(layout))
    ctrl_link = open_link(bus, rx_ids=controller_rx_ids(layout))
    try:
        emulator = build_emulator(cfg, 1, emu_link, layout)
        loop = ControlLoop(cfg, "arcnn", ctrl_link, layout, notifier=Notifier.from_env(), peers=[emulator])
        stall = threading.Event()
        real_cycle = loop.node.cycle

        def cycle(k, t):
            if loop.node.cycles == 800:
                stall.set()
                time.sleep(1.5)  # the loop thread hangs; housekeeping does not
            return real_cycle(k, t)

        loop.node.cycle = cycle
        t = threading.Thread(target=loop.run, args=(2.5,), daemon=True)
        t.start()
        kicks = []
        end = time.monotonic() + 8.0
        while t.is_alive() and time.monotonic() < end:
            try:
                msg = sock.recv(4096).decode()
            except socket.timeout:
                continue
            if "WATCHDOG=1" in msg.splitlines():
                kicks.append((time.monotonic(), stall.is_set()))
        t.join(2.0)
    finally:
        ctrl_link.close()
        emu_link.close()
        sys.setswitchinterval(switch_interval)
        (gc.enable if gc_enabled else gc.disable)()
    assert any(not during for _, during in kicks), "no watchdog kicks before the stall"
    stall_kicks = [ts for ts, during in kicks if during]
    # At most one kick can be in flight as the stall begins; then silence.  After
    # a 1.5 s stall the pacer latches its stall fault, so the watchdog stays off
    # and systemd would restart the service.
    assert len(stall_kicks) <= 1, f"watchdog kept being fed during/after the stall: {len(stall_kicks)}"
    assert not loop.pacer.healthy
    assert loop.supervisor.fault.name == "LOOP_STALL"


def test_run_with_a_plant_integrated_past_any_use_times_its_sensors_out_and_says_why():
    """`run` on a 1e-300 kg load: the plant state goes non-finite at once, the emulator stops
    publishing, the controller latches SENSOR_TIMEOUT (valve safe), and the summary counts the samples."""
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "run", "--duration-s", "0.5", "--json", "--no-record",
                           "--set", "plant.mass_kg=1e-300"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["fault"] == "SENSOR_TIMEOUT" and summary["controller_errors"] == 0
    assert summary["emulator"]["nonfinite_samples"] > 100


def test_the_final_summary_says_whether_the_fused_step_still_matched_its_controller():
    """The real-time daemons check the fixed-attributes promise of the fused step once, at exit
    (``controller_fused_step_held``): True for a healthy run, False (and an error logged) if a
    fixed attribute was rebound while the loop ran, None for a controller without a fused step."""
    import dataclasses

    from drivers.bus import open_link
    from runtime.config.tree import load_config
    from runtime.frames import controller_rx_ids, layout_for
    from runtime.rt.daemon import ControlLoop

    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "run", "--duration-s", "0.3", "--json", "--no-record"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["controller_fused_step_held"] is True

    cfg = load_config()
    bus = dataclasses.replace(cfg.bus, channel=f"fused-held-{os.getpid()}")
    cfg = dataclasses.replace(cfg, bus=bus)
    layout = layout_for(cfg)
    for name, expected in (("arcnn", False), ("pid", None)):
        link = open_link(bus, rx_ids=controller_rx_ids(layout))
        try:
            loop = ControlLoop(cfg, name, link, layout)
            assert "controller_fused_step_held" not in loop.summary()  # not on every tick
            ctrl = loop.control.controller
            if expected is False:
                assert loop.summary(final=True)["controller_fused_step_held"] is True
                ctrl.estimator.a = ctrl.estimator.a * 0.5  # a fixed attribute rebound
            assert loop.summary(final=True)["controller_fused_step_held"] is expected
        finally:
            link.close()


def test_the_emulated_plant_s_cost_a_period_is_measured_and_a_budget_it_overruns_is_said(monkeypatch):
    """`run` and `plant` time the plant model before they start: `plant.substeps` and
    `loop.period_s` are each valid alone, but 1000 RK4 steps a period overran a 1 ms loop (1.5 ms
    here) and the daemon only said OVERRUN_STREAK.  Now a warning names the keys."""
    import logging

    from runtime.config.tree import load_config
    from runtime.rt import plantcost

    cfg = load_config(sets=["plant.substeps=1000"])
    cost = plantcost.plant_period_cost_us(cfg, 4)
    assert math.isfinite(cost) and cost > 0.0

    class Log:
        def __init__(self):
            self.lines = []

        def warning(self, fmt, *a):
            self.lines.append(fmt % a)

    period_us = cfg.loop.period_s * 1e6
    for measured, warned in ((0.49 * period_us, False), (0.51 * period_us, True), (1.5 * period_us, True)):
        monkeypatch.setattr(plantcost, "plant_period_cost_us", lambda *_a, m=measured: m)
        log = Log()
        assert plantcost.check_plant_budget(cfg, 4, log) == measured
        assert bool(log.lines) == warned
        if warned:
            assert "plant.substeps=1000" in log.lines[0] and "loop.period_s" in log.lines[0]
    monkeypatch.undo()
    # The default rig's plant takes a small share of its period: `run` says nothing and reports the cost.
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "run", "--duration-s", "0.2", "--json", "--no-record"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "cannot keep real time" not in proc.stderr
    assert 0.0 < json.loads(proc.stdout)["emulator"]["model_period_cost_us"] < 0.5 * period_us

"""`arcnn-hil status`: the live view from CONTROLLER_STATUS (and EMULATOR_STATUS) frames."""
from __future__ import annotations

import dataclasses
import gc
import io
import json
import os
import sys
import threading

import pytest

from drivers.bus import open_link
from runtime.config.tree import load_config
from runtime.control.supervisor import Fault, State
from runtime.frames import controller_rx_ids, emulator_rx_ids, layout_for
from runtime.rt.status import StatusView, format_view, watch

from conftest import CONFIGS


@pytest.fixture(scope="module")
def layout(rig_cfg):
    return layout_for(rig_cfg)


def heartbeat(layout, counter, state=State.ARMED, fault=Fault.NONE, cycles=0, jitter=0, err=0.0):
    cst = layout["controller_status"]
    return cst.can_id, cst.encode((int(state), int(fault), cycles & 0xFFFF, jitter, err), counter)


def test_the_view_of_a_heartbeat_stream(layout, rig_cfg):
    view = StatusView(layout, rig_cfg.e2e, window_s=1.0)
    ms = 1_000_000
    # 10 Hz heartbeats, 100 cycles apart, the counter wrapping through 65535.
    for i in range(12):
        cid, data = heartbeat(layout, i, cycles=65_300 + 100 * i, jitter=480, err=(i % 4) * 1e-5)
        view.offer(cid, data, i * 100 * ms)
    snap = view.snapshot(1_150 * ms)
    assert snap["state"] == "ARMED" and snap["fault"] == "NONE" and snap["fault_code"] == 0
    assert snap["cycle_rate_hz"] == pytest.approx(1000.0)  # across the wrap
    assert snap["cycle_counter"] == (65_300 + 1100) & 0xFFFF
    assert snap["jitter_p99_us"] == 480  # 16 µs steps on the frame: 480 is one
    assert snap["tracking_error_m"] == pytest.approx(3e-5)  # the last heartbeat's
    assert snap["tracking_error_max_m"] == pytest.approx(3e-5)  # the largest of the last second
    assert not snap["silent"] and snap["heartbeats"] == 12 and snap["age_s"] == pytest.approx(0.05)
    assert view.snapshot(1_500 * ms)["silent"]  # three periods without a heartbeat
    # A frame with a broken CRC is counted, not shown.
    cid, data = heartbeat(layout, 12, state=State.FAULT, fault=Fault.TRACKING_ERROR)
    view.offer(cid, bytes([data[0] ^ 0xFF]) + data[1:], 1_200 * ms)
    assert view.snapshot(1_200 * ms)["state"] == "ARMED" and view.rejected == 1
    view.offer(*heartbeat(layout, 12, state=State.FAULT, fault=Fault.TRACKING_ERROR, cycles=0), 1_300 * ms)
    snap = view.snapshot(1_300 * ms)
    assert snap["state"] == "FAULT" and snap["fault"] == "TRACKING_ERROR" and snap["fault_code"] == 7
    lines = format_view(snap, "virtual:x")
    assert "FAULT" in lines[1] and "TRACKING_ERROR (7)" in lines[1]


class FakeLink:
    def __init__(self, frames, clock):
        self.frames = list(frames)
        self.clock = clock

    def recv(self, timeout_s):
        if self.frames and self.frames[0][2] <= self.clock[0] + int(timeout_s * 1e9):
            f = self.frames.pop(0)
            self.clock[0] = max(self.clock[0], f[2])
            return f
        self.clock[0] += int(timeout_s * 1e9) + 1
        return None

    def drain(self, handler, n):
        return 0


def test_the_terminal_view_redraws_in_place_and_json_is_a_line_a_second(layout, rig_cfg):
    ms = 1_000_000
    frames = [(*heartbeat(layout, i, cycles=100 * i), 10 * ms + i * 100 * ms) for i in range(30)]
    clock = [0]
    out = io.StringIO()
    watch(FakeLink(frames, clock), StatusView(layout, rig_cfg.e2e), duration_s=2.0, as_json=False, out=out,
          clock_ns=lambda: clock[0])
    text = out.getvalue()
    draws = text.count("arcnn-hil status")
    assert draws >= 6  # four a second
    assert text.count("\x1b[6F") == draws - 1  # each redraw goes back up over the previous view
    clock[0] = 0
    out = io.StringIO()
    watch(FakeLink(frames, clock), StatusView(layout, rig_cfg.e2e), duration_s=2.5, as_json=True, out=out,
          clock_ns=lambda: clock[0])
    lines = [json.loads(line) for line in out.getvalue().splitlines()]
    assert [round(x["t_s"]) for x in lines] == [1, 2]
    assert lines[-1]["cycle_rate_hz"] == pytest.approx(1000.0)


def test_status_of_a_running_controller():
    """The daemon's loop in a thread on a virtual channel; the status reader on the same channel."""
    from runtime.rt.daemon import ControlLoop
    from plant_emulator.node import build_emulator

    switch_interval, gc_enabled = sys.getswitchinterval(), gc.isenabled()
    cfg = load_config(CONFIGS / "emulated-rig.yaml")
    bus = dataclasses.replace(cfg.bus, interface="virtual", channel=f"status-{os.getpid()}", kwargs={})
    cfg = dataclasses.replace(cfg, bus=bus, supervisor=dataclasses.replace(cfg.supervisor, auto_enable=True))
    cfg = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, rt_priority=0, lock_memory=False))
    layout = layout_for(cfg)
    emu_link = open_link(bus, rx_ids=emulator_rx_ids(layout))
    ctrl_link = open_link(bus, rx_ids=controller_rx_ids(layout))
    view = StatusView(layout, cfg.e2e)
    status_link = open_link(bus, rx_ids=view.rx_ids)
    out = io.StringIO()
    try:
        loop = ControlLoop(cfg, "arcnn", ctrl_link, layout, peers=[build_emulator(cfg, 1, emu_link, layout)])
        t = threading.Thread(target=loop.run, args=(2.7,), daemon=True)
        t.start()
        watch(status_link, view, duration_s=2.2, as_json=True, out=out)
        t.join(10)
        summary = loop.summary()
    finally:
        for link in (status_link, ctrl_link, emu_link):
            link.close()
        sys.setswitchinterval(switch_interval)
        (gc.enable if gc_enabled else gc.disable)()
    lines = [json.loads(line) for line in out.getvalue().splitlines()]
    assert len(lines) >= 2
    last = lines[-1]
    assert last["controller_seen"] and not last["silent"]
    if summary["fault"] == "NONE":  # (a host stall can trip the tracking limit: then the view says FAULT)
        assert last["state"] == "ARMED" and last["fault"] == "NONE"
    else:
        assert last["fault"] == summary["fault"]
    assert last["emulator"] is not None and last["emulator"]["state"] in ("RUNNING", "VALVE_FAILSAFE", "FAULT")
    # Heartbeats at 10 Hz for a second carry 100 cycles each: a rate near 1 kHz, not 10 Hz.
    assert 300 < last["cycle_rate_hz"] < 3000
    # The error on the frame is the loop's own |e| (1 µm steps), never more than its maximum.
    assert 0 < last["tracking_error_max_m"] <= summary["tracking_error_max_m"] + 1e-6
    assert view.heartbeats >= 15 and view.rejected == 0  # 10 Hz for 2.2 s


def test_status_without_a_controller_says_so(caplog):
    from runtime.cli import main

    rc = main(["status", "--duration-s", "0.3", "--json", "--set", f"bus.channel=nobody-{os.getpid()}"])
    assert rc == 4
    assert "no valid CONTROLLER_STATUS heard" in caplog.text


@pytest.mark.slow
def test_status_of_the_daemons_in_other_processes(namespace, tmp_path):
    """`plant`, `control` and `status` as three processes over udp_multicast, in a private namespace."""
    from netns import run_in_netns

    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(f"extends: {CONFIGS / 'emulated-rig.yaml'}\n"
                   "bus: {interface: udp_multicast, channel: 239.74.163.7}\nsupervisor: {sensor_timeout_s: 0.5}\n")
    cli = [sys.executable, "-m", "runtime.cli"]
    rec = str(tmp_path / "rec")
    plant = cli + ["plant", "--config", str(cfg), "--duration-s", "6", "--record", rec]
    ctl = cli + ["control", "--config", str(cfg), "--auto-enable", "--duration-s", "5", "--record", rec]
    status = cli + ["status", "--config", str(cfg), "--json", "--duration-s", "4.5"]
    p, c, s = run_in_netns([plant, ctl, status], timeout_s=60, stagger_s=0.5)
    assert p.returncode == 0 and c.returncode == 0, (p.stderr[-2000:], c.stderr[-2000:])
    assert s.returncode == 0, s.stderr[-2000:]
    lines = [json.loads(line) for line in s.stdout.splitlines()]
    assert len(lines) == 4  # one a second
    seen = [x for x in lines if x["controller_seen"]]
    assert seen and seen[-1]["state"] in ("ARMED", "FAULT") and seen[-1]["emulator"] is not None
    assert 300 < seen[-1]["cycle_rate_hz"] < 3000
    # Both daemons left their records; the controller's replays.
    from runtime.sim.record import find_records
    from runtime.sim.replay import replay

    recs = {r.name.split("_", 1)[1]: r for r in find_records(rec)}
    assert set(recs) == {"control-arcnn", "plant-case1"}
    assert replay(recs["control-arcnn"])["match"]

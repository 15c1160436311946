"""kill -9 / SIGSTOP / SIGTERM on either process of a two-process rig: the valve ends safe, in time.

`arcnn-hil plant` (sync mode, the rig default) and `arcnn-hil control
--auto-enable` talk over udp_multicast inside ONE private network namespace
(tests/netns.py: its only interface is ``lo``).  A listener in the same
namespace logs every VALVE_COMMAND and EMULATOR_STATUS frame with its
CLOCK_MONOTONIC receipt time (system-wide, so comparable with the
orchestrator's signal times).  Per attempt the orchestrator starts both
processes, waits until the controller is armed and the emulator follows it,
sends the signal to one of them and records when.

What is asserted, from the listener's log:

* the controller dies or stops (SIGKILL, SIGSTOP, SIGTERM): the emulator's
  valve goes to its safe command (EMULATOR_STATUS leaves RUNNING; the
  emulator sends it at once on the change) within
  ``emulator.command_timeout_s`` plus a slack for this VM's wake-ups; in sync
  mode no SYNC arrives any more, so this is the emulator's own command timer
  (runtime: plant_emulator/node.py ``service``);
* the emulator dies or stops: the controller latches SENSOR_TIMEOUT and its
  valve frames turn to the safe command with enable 0 within
  ``supervisor.sensor_timeout_s`` plus the slack;
* after SIGCONT the stopped process carries on without a crash, and SIGTERM
  then stops both with exit code 0 (the killed one: -9).

Retry policy as tests/test_sigterm.py: this VM's host stalls a vCPU for
1-8 ms a few times a minute and sometimes for 50-300 ms, so each case gets up
to ``ATTEMPTS`` attempts, stops at the first within the tight bound, and every
attempt must be within the hard bound.  The figures are printed (``-s``) and
in the safety report.
"""
from __future__ import annotations

import json
import os
import sys
import textwrap

import pytest
import yaml

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from netns import ORCHESTRATOR_HELPERS, placement, run_in_netns  # noqa: E402

from runtime.config.tree import DEFAULT_CONFIG  # noqa: E402

pytestmark = [pytest.mark.netns, pytest.mark.slow]

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GROUP = "239.74.163.3"
ATTEMPTS = 3
ARMED_FRAMES = 300     # valve frames with enable 1 before the signal (~0.3 s armed)
STOP_S = 0.8           # how long a SIGSTOP lasts (longer than the sensor timeout below)
TIGHT_SLACK_S = 0.030  # wake-up allowance of the tight bound
HARD_SLACK_S = 0.500   # ... of the bound every attempt must meet
# As in tests/test_two_process.py: a host stall of one vCPU must not trip the
# controller's sensor timeout before the signal (the rig default is 5 ms).
SENSOR_TIMEOUT_S = 0.5
COMMAND_TIMEOUT_S = 0.02  # the emulator's (configs/emulated-rig.yaml, README)

LISTENER = textwrap.dedent("""
    import json, signal, sys
    from drivers.bus import BusConfig, open_link
    from runtime.frames import load_frames

    group, log_path, ready_path = sys.argv[1:4]
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    layout = load_frames()
    vlv, est = layout["valve"], layout["emulator_status"]
    bus = BusConfig(interface="udp_multicast", channel=group)
    with open_link(bus, rx_ids=[vlv.can_id, est.can_id]) as link, open(log_path, "w", buffering=1) as log:
        open(ready_path, "w").close()
        while not stop:
            frame = link.recv(0.05)
            if frame is None:
                continue
            can_id, data, t_rx = frame
            if can_id == vlv.can_id:
                cmd, en = vlv.decode(data)
                log.write(json.dumps({"t": t_rx, "f": "valve", "cmd": cmd, "en": en}) + "\\n")
            else:
                state, age_ms, cycle = est.decode(data)
                log.write(json.dumps({"t": t_rx, "f": "emu", "state": state}) + "\\n")
""")

ORCHESTRATOR = ORCHESTRATOR_HELPERS + textwrap.dedent("""
    spec = json.loads(sys.argv[1])
    mono = time.monotonic_ns
    d = spec["dir"]
    log_path = os.path.join(d, "frames.jsonl")
    ready = os.path.join(d, "listener.ready")

    def first_safe(target, t_sig):
        for f in frames_since(log_path, t_sig):
            if (f["f"] == "emu" and f["state"] != 0) if target == "control" else (f["f"] == "valve" and f["en"] == 0):
                return (f["t"] - t_sig) / 1e9
        return None

    listener = subprocess.Popen([sys.executable, spec["listener"], spec["group"], log_path, ready],
                                stdin=subprocess.DEVNULL, stderr=open(os.path.join(d, "listener.err"), "w"))
    report = {"attempts": []}
    try:
        if not wait_for(lambda: os.path.exists(ready), 15):
            report["error"] = "listener never became ready"
            raise SystemExit
        for i, (target, signame, tight_s) in enumerate(spec["attempts"]):
            done = [a for a in report["attempts"] if a["target"] == target and a["signal"] == signame]
            if any(a.get("safe_s") is not None and a["safe_s"] <= tight_s for a in done):
                continue  # this case met its tight bound already
            a = {"target": target, "signal": signame, "index": i}
            report["attempts"].append(a)
            t_start = a["t_start"] = mono()
            plant = subprocess.Popen(spec["plant_pre"] + spec["cli"] + ["plant", "--config", spec["config"]],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=open(os.path.join(d, f"plant{i}.err"), "w"))
            time.sleep(0.2)
            ctl = subprocess.Popen(spec["ctl_pre"] + spec["cli"] + ["control", "--config", spec["config"],
                                                                     "--auto-enable"],
                                   stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                   stderr=open(os.path.join(d, f"control{i}.err"), "w"))
            procs = {"plant": plant, "control": ctl}
            try:
                def ready_to_fire():
                    fs = frames_since(log_path, t_start)
                    return (sum(f["f"] == "valve" and f["en"] == 1 for f in fs) >= spec["armed_frames"]
                            and any(f["f"] == "emu" and f["state"] == 0 for f in fs))
                if not wait_for(lambda: ctl.poll() is not None or plant.poll() is not None or ready_to_fire(), 20) \\
                        or ctl.poll() is not None or plant.poll() is not None:
                    a["error"] = f"not armed and followed (exit codes {ctl.poll()}, {plant.poll()})"
                    continue
                t_sig = a["t_sig"] = mono()
                os.kill(procs[target].pid, getattr(signal, signame))
                wait_for(lambda: first_safe(target, t_sig) is not None, 3.0, step=0.002)
                a["safe_s"] = first_safe(target, t_sig)
                if signame == "SIGSTOP":
                    time.sleep(max(0.0, spec["stop_s"] - (mono() - t_sig) / 1e9))
                    a["t_cont"] = mono()
                    os.kill(procs[target].pid, signal.SIGCONT)
                    time.sleep(1.0)
                    a["alive_after_cont"] = procs[target].poll() is None
                elif signame == "SIGTERM":
                    try:
                        a["target_rc"] = procs[target].wait(5)
                    except subprocess.TimeoutExpired:
                        a["target_rc"] = "no exit within 5 s of SIGTERM"
                time.sleep(0.1)
                a["t_end"] = mono()
            finally:
                a["rc"] = {name: stop(p) for name, p in procs.items()}
                a["stderr"] = {name: open(os.path.join(d, f"{name}{i}.err")).read()[-3000:] for name in procs}
    finally:
        listener.send_signal(signal.SIGTERM)
        listener.wait(5)
        print(json.dumps(report))
""")


def _cli() -> list[str]:
    return [sys.executable, "-m", "runtime.cli"]


def write_config(tmp_path) -> str:
    with open(DEFAULT_CONFIG, encoding="utf-8") as fh:
        data = yaml.safe_load(fh)
    data["bus"] = {"interface": "udp_multicast", "channel": GROUP}
    data.setdefault("supervisor", {})["sensor_timeout_s"] = SENSOR_TIMEOUT_S
    emu = data.setdefault("emulator", {})
    emu.update(mode="sync", command_timeout_s=COMMAND_TIMEOUT_S)
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def tight_bound(target: str) -> float:
    return (COMMAND_TIMEOUT_S if target == "control" else SENSOR_TIMEOUT_S) + TIGHT_SLACK_S


def hard_bound(target: str) -> float:
    return (COMMAND_TIMEOUT_S if target == "control" else SENSOR_TIMEOUT_S) + HARD_SLACK_S


def run_matrix(tmp_path, cases: list[tuple[str, str]]) -> tuple[list[dict], list[dict]]:
    cfg = write_config(tmp_path)
    (tmp_path / "listener.py").write_text(LISTENER)
    (tmp_path / "orchestrator.py").write_text(ORCHESTRATOR)
    plant_pre, ctl_pre = placement()
    attempts = [(t, s, tight_bound(t)) for t, s in cases for _ in range(ATTEMPTS)]
    spec = {"dir": str(tmp_path), "listener": str(tmp_path / "listener.py"), "group": GROUP, "config": cfg,
            "cli": _cli(), "plant_pre": plant_pre, "ctl_pre": ctl_pre, "attempts": attempts,
            "armed_frames": ARMED_FRAMES, "stop_s": STOP_S}
    r, = run_in_netns([[sys.executable, str(tmp_path / "orchestrator.py"), json.dumps(spec)]],
                      timeout_s=12 * len(attempts) + 30, cwd=REPO)
    assert r.returncode == 0, r.stderr[-3000:]
    report = json.loads(r.stdout.strip().splitlines()[-1])
    assert "error" not in report, report
    frames = [json.loads(line) for line in (tmp_path / "frames.jsonl").read_text().splitlines()
              if line.endswith("}")]
    for a in report["attempts"]:
        if "t_sig" in a:
            a["safe_s"] = safe_time_s(a, frames)
            first_disabled = next((f for f in frames if f["t"] >= a["t_sig"] and f["f"] == "valve"
                                   and f["en"] == 0), None)
            a["controller_safe_frame_s"] = None if first_disabled is None else (first_disabled["t"] - a["t_sig"]) / 1e9
    return report["attempts"], frames


def safe_time_s(a: dict, frames: list[dict]) -> float | None:
    """Signal → the first frame that shows the valve safe (emulator status, or the controller's valve frame)."""
    after = [f for f in frames if a["t_sig"] <= f["t"] <= a.get("t_end", a["t_sig"] + 5e9)]
    if a["target"] == "control":
        hit = next((f for f in after if f["f"] == "emu" and f["state"] != 0), None)
    else:
        hit = next((f for f in after if f["f"] == "valve" and f["en"] == 0), None)
    return None if hit is None else (hit["t"] - a["t_sig"]) / 1e9


def check_case(attempts: list[dict], frames: list[dict], target: str, signame: str) -> list[float]:
    mine = [a for a in attempts if a["target"] == target and a["signal"] == signame]
    assert mine, f"no attempt for {target} {signame}"
    times = []
    for a in mine:
        assert "error" not in a, a
        assert a["safe_s"] is not None, f"{target} {signame}: the valve never showed safe: {a['stderr']}"
        times.append(a["safe_s"])
        other = "plant" if target == "control" else "control"
        assert a["rc"][other] == 0, (other, a["rc"], a["stderr"][other])
        if signame == "SIGKILL":
            assert a["rc"][target] == -9, a["rc"]
        elif signame == "SIGTERM":
            assert a["target_rc"] == 0 and a["rc"][target] == 0, (a["rc"], a["stderr"][target])
        else:  # SIGSTOP then SIGCONT: carries on, then stops cleanly on SIGTERM
            assert a["alive_after_cont"] and a["rc"][target] == 0, (a["rc"], a["stderr"][target])
        if target == "control":
            # While the controller is gone or stopped, the emulator never goes back to RUNNING.
            end = a.get("t_cont", a["t_end"])
            t_safe = a["t_sig"] + a["safe_s"] * 1e9
            assert not [f for f in frames if f["f"] == "emu" and t_safe < f["t"] < end and f["state"] == 0]
        else:
            assert "SENSOR_TIMEOUT" in a["stderr"]["control"], a["stderr"]["control"][-800:]
    extra = ""
    if target == "control" and signame == "SIGTERM":
        extra = " (the controller's own safe frame after " + ", ".join(
            f"{a['controller_safe_frame_s'] * 1e3:.1f}" if a["controller_safe_frame_s"] is not None else "-"
            for a in mine) + " ms)"
    print(f"{target} {signame}: valve safe after {', '.join(f'{t * 1e3:.1f}' for t in times)} ms{extra}")
    assert min(times) <= tight_bound(target), f"no attempt within {tight_bound(target) * 1e3:.0f} ms: {times}"
    assert max(times) <= hard_bound(target), f"an attempt took more than {hard_bound(target)} s: {times}"
    return times


CASES = [(t, s) for t in ("control", "plant") for s in ("SIGKILL", "SIGSTOP", "SIGTERM")]


@pytest.fixture(scope="module")
def matrix(namespace, tmp_path_factory):
    return run_matrix(tmp_path_factory.mktemp("kill-matrix"), CASES)


@pytest.mark.parametrize("signame", ["SIGKILL", "SIGSTOP", "SIGTERM"])
def test_controller_dies_or_stops_the_emulator_valve_fails_safe_in_time(matrix, signame):
    """kill -9 of the controller in sync mode: no SYNC any more; the emulator's own timer centres the valve."""
    check_case(*matrix, "control", signame)


@pytest.mark.parametrize("signame", ["SIGKILL", "SIGSTOP", "SIGTERM"])
def test_emulator_dies_or_stops_the_controller_goes_safe_in_time(matrix, signame):
    check_case(*matrix, "plant", signame)

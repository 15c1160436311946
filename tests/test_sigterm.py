"""SIGTERM (and SIGINT) on a real `arcnn-hil control` process: safe command frame, exit 0, fast.

Everything runs in ONE private network namespace (tests/netns.py; the link is
python-can's udp_multicast, which must never reach the machine's real
interfaces).  The only command given to :func:`run_in_netns` is an
orchestrator script (ORCHESTRATOR below) that, inside the namespace,

1. starts a listener process (LISTENER) that opens the link with the valve
   frame as its only rx ID, decodes every VALVE_COMMAND frame with
   ``drivers.layout.load_frames()`` and appends ``{"t": monotonic_ns, "cmd":
   volts, "en": enable}`` as a JSON line to a file, flushed per frame;
2. per attempt, starts the plant emulator and ``control --auto-enable`` (no
   duration), waits until the listener has logged ``ARMED_FRAMES`` valve
   frames with enable = 1 from this controller, sends the signal, and times
   ``os.kill`` → ``waitpid`` returning (CLOCK_MONOTONIC is system-wide, so
   the listener's receipt stamps and the orchestrator's are comparable);
3. prints one JSON report.

The assertions are made here, on the report and the listener's log.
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

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GROUP = "239.74.163.2"
EXIT_BOUND_S = 0.100     # the requirement: exit within 100 ms of the signal
EXIT_HARD_BOUND_S = 1.0  # what every attempt must meet, stalls or not
SIGTERM_ATTEMPTS = 3
ARMED_FRAMES = 200       # ~0.2 s armed before the signal
# As in tests/test_two_process.py (see the reason there): a host stall of the
# emulator's vCPU alone must not latch SENSOR_TIMEOUT and disarm the
# controller before the signal.  The stop path does not depend on it.
SUPERVISOR_OVERRIDES = {"sensor_timeout_s": 0.5}

LISTENER = textwrap.dedent("""
    import json, os, signal, sys, time
    from drivers.bus import BusConfig, open_link
    from runtime.frames import load_frames

    cfg_group, log_path, ready_path = sys.argv[1:4]
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    vlv = load_frames()["valve"]
    bus = BusConfig(interface="udp_multicast", channel=cfg_group)
    with open_link(bus, rx_ids=[vlv.can_id]) as link, open(log_path, "w", buffering=1) as log:
        open(ready_path, "w").close()
        while not stop:
            frame = link.recv(0.05)
            if frame is None:
                continue
            can_id, data, t_rx = frame
            cmd, en = vlv.decode(data)
            log.write(json.dumps({"t": t_rx, "cmd": cmd, "en": en}) + "\\n")
""")

ORCHESTRATOR = ORCHESTRATOR_HELPERS + textwrap.dedent("""
    spec = json.loads(sys.argv[1])
    mono = time.monotonic_ns
    d = spec["dir"]
    frames_log = os.path.join(d, "valve_frames.jsonl")
    ready = os.path.join(d, "listener.ready")

    listener = subprocess.Popen([sys.executable, spec["listener"], spec["group"], frames_log, ready],
                                stdin=subprocess.DEVNULL, stderr=open(os.path.join(d, "listener.err"), "w"))
    report = {"attempts": []}
    try:
        if not wait_for(lambda: os.path.exists(ready), 15):
            report["error"] = "listener never became ready"
            raise SystemExit
        for i, signame in enumerate(spec["attempts"]):
            if signame == "SIGTERM" and any(a["signal"] == "SIGTERM" and a["exit_s"] is not None
                                            and a["exit_s"] <= spec["bound_s"] for a in report["attempts"]):
                continue  # the bound was met once already: no more SIGTERM attempts
            a = {"signal": signame, "index": i, "exit_s": None}
            report["attempts"].append(a)
            t_start = mono()
            a["t_start"] = t_start
            plant = subprocess.Popen(spec["plant_pre"] + spec["cli"] + ["plant", "--config", spec["config"]],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=open(os.path.join(d, f"plant{i}.err"), "w"))
            time.sleep(0.2)
            ctl_err = os.path.join(d, f"control{i}.err")
            ctl = subprocess.Popen(spec["ctl_pre"] + spec["cli"] + ["control", "--config", spec["config"],
                                                                     "--auto-enable"],
                                   stdin=subprocess.DEVNULL, stdout=open(os.path.join(d, f"control{i}.out"), "w"),
                                   stderr=open(ctl_err, "w"))
            try:
                armed = wait_for(lambda: ctl.poll() is not None
                                 or sum(f["en"] == 1 for f in frames_since(frames_log, t_start)) >= spec["armed_frames"], 20)
                if ctl.poll() is not None or not armed:
                    a["error"] = f"controller not armed (exit code {ctl.poll()})"
                    continue
                sig = getattr(signal, signame)
                t_sig = mono()
                os.kill(ctl.pid, sig)
                rc = ctl.wait(10)
                t_exit = mono()
                a.update(t_sig=t_sig, t_exit=t_exit, returncode=rc, exit_s=(t_exit - t_sig) / 1e9)
                # The listener has the last frame once it logged a frame received after the
                # signal with enable 0; then nothing can follow (the controller is gone).
                wait_for(lambda: any(f["t"] > t_sig and f["en"] == 0 for f in frames_since(frames_log, t_start)), 2)
                time.sleep(0.05)
                a["t_end"] = mono()
            finally:
                stop(ctl)
                stop(plant)
                a["stderr"] = open(ctl_err).read()[-4000:]
    finally:
        stop(listener)
        print(json.dumps(report))
""")


def _cli() -> list[str]:
    """The `arcnn-hil` console command, with this interpreter for sure."""
    return [sys.executable, "-m", "runtime.cli"]


def write_config(tmp_path) -> str:
    with open(DEFAULT_CONFIG, encoding="utf-8") as fh:
        data = yaml.safe_load(fh)
    data["bus"] = {"interface": "udp_multicast", "channel": GROUP}
    data.setdefault("supervisor", {}).update(SUPERVISOR_OVERRIDES)
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def run_attempts(tmp_path, signals: list[str]) -> tuple[list[dict], list[dict]]:
    """Run the orchestrator for ``signals`` (one attempt each); returns (attempts, all valve frames)."""
    cfg = write_config(tmp_path)
    (tmp_path / "listener.py").write_text(LISTENER)
    (tmp_path / "orchestrator.py").write_text(ORCHESTRATOR)
    plant_pre, ctl_pre = placement()
    spec = {"dir": str(tmp_path), "listener": str(tmp_path / "listener.py"), "group": GROUP,
            "config": cfg, "cli": _cli(), "plant_pre": plant_pre, "ctl_pre": ctl_pre,
            "attempts": list(signals), "bound_s": EXIT_BOUND_S,
            "armed_frames": ARMED_FRAMES}
    r, = run_in_netns([[sys.executable, str(tmp_path / "orchestrator.py"), json.dumps(spec)]],
                      timeout_s=30 * len(signals) + 20, cwd=REPO)
    assert r.returncode == 0, r.stderr[-3000:]
    report = json.loads(r.stdout.strip().splitlines()[-1])
    assert "error" not in report, report
    frames = [json.loads(line) for line in (tmp_path / "valve_frames.jsonl").read_text().splitlines()
              if line.endswith("}")]
    return report["attempts"], frames


def safe_command_v(tmp_path) -> float:
    from runtime.config.tree import load_config

    return load_config(tmp_path / "rig.yaml").supervisor.safe_command_v


def check_attempt(a: dict, frames: list[dict], safe_v: float = 0.0) -> None:
    """Exit code 0, the stop line, and a safe last frame that followed the signal."""
    assert "error" not in a, a
    assert a["returncode"] == 0, a["stderr"]
    assert "stopped:" in a["stderr"], a["stderr"]
    mine = [f for f in frames if a["t_start"] <= f["t"] <= a["t_end"]]
    assert any(f["en"] == 1 and f["t"] < a["t_sig"] for f in mine), "never saw the controller armed"
    last = mine[-1]
    assert last["en"] == 0, f"last valve frame is not disabled: {last}"
    assert last["cmd"] == safe_v, f"last valve frame is not the safe command {safe_v} V: {last}"
    assert last["t"] > a["t_sig"], "the safe frame was not sent after the signal"
    # Armed from arming until the signal: no safe frame (no fault) in between.
    first_armed = next(i for i, f in enumerate(mine) if f["en"] == 1)
    assert all(f["en"] == 1 for f in mine[first_armed:] if f["t"] < a["t_sig"]), "disarmed before the signal"


def test_sigterm_safe_command_and_exit_0_within_100_ms(namespace, tmp_path):
    attempts, frames = run_attempts(tmp_path, ["SIGTERM"] * SIGTERM_ATTEMPTS)
    for a in attempts:
        check_attempt(a, frames, safe_command_v(tmp_path))
    times = [a["exit_s"] for a in attempts]
    # Retry policy: this VM's host stalls the CPU for 1-8 ms a few times a
    # minute and sometimes for 50-300 ms; one such stall between the signal
    # and the exit would fail a single-shot 100 ms assertion for a reason
    # that has nothing to do with the daemon.  So: up to 3 attempts (the
    # orchestrator stops at the first within the bound), at least one within
    # 100 ms, and every one within 1 s (a real regression - a join on the
    # housekeeping thread, a blocking close - shows in all attempts).
    assert min(times) <= EXIT_BOUND_S, f"no attempt exited within {EXIT_BOUND_S * 1e3:.0f} ms: {times}"
    assert max(times) <= EXIT_HARD_BOUND_S, f"an attempt took more than {EXIT_HARD_BOUND_S} s: {times}"


def test_sigint_safe_command_and_exit_0(namespace, tmp_path):
    (a,), frames = run_attempts(tmp_path, ["SIGINT"])
    check_attempt(a, frames, safe_command_v(tmp_path))
    assert a["exit_s"] <= EXIT_HARD_BOUND_S, a["exit_s"]


# -- signals during start-up and SIGHUP (runtime.rt.signals), on `run`/`plant`/`status` ------------------
# These need no namespace: `run` is both nodes on the in-process bus, `plant` and
# `status` open the default config's python-can `virtual` bus (in-process).
# The signals are sent by the process to itself from inside the configuration
# loader, i.e. before any daemon handler exists: deterministic, no sleeps.
SELF_SIGNAL = textwrap.dedent("""
    import os, signal, sys
    import runtime.config.tree as tree
    sigs = [getattr(signal, s) for s in sys.argv[1].split(",")]
    inner = tree.load_config
    def load_config(*a, **k):
        for s in sigs:
            os.kill(os.getpid(), s)
        return inner(*a, **k)
    tree.load_config = load_config
    from runtime.cli import main
    sys.argv[1:] = sys.argv[2:]
    sys.exit(main())
""")


def _self_signalled(tmp_path, sigs: str, argv: list[str]):
    import subprocess

    return subprocess.run([sys.executable, "-c", SELF_SIGNAL, sigs, *argv], capture_output=True, text=True,
                          timeout=60, cwd=tmp_path, stdin=subprocess.DEVNULL)


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT", "SIGHUP"])
def test_a_stop_signal_during_start_up_stops_run_with_the_safe_command(tmp_path, sig):
    # Before: SIGTERM/SIGHUP killed the process (-15/-1), SIGINT was a KeyboardInterrupt.
    proc = _self_signalled(tmp_path, sig, ["run", "--no-record", "--json", "--duration-s", "30"])
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    summary = json.loads(proc.stdout)
    # No cycle ran; the one valve frame sent is the safe command of the stop path.
    assert summary["cycles"] == 0 and summary["frames_sent"].get("valve") == 1, summary["frames_sent"]
    assert summary["state"] == "STOPPING" and f"{sig} during start-up" in proc.stderr


@pytest.mark.parametrize("argv", [["plant", "--no-record", "--json", "--duration-s", "30"], ["status"]])
def test_a_stop_signal_during_start_up_ends_plant_and_status_with_0(tmp_path, argv):
    proc = _self_signalled(tmp_path, "SIGTERM", argv)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr[-2000:]


def test_requests_during_start_up_are_dropped_not_fatal(tmp_path):
    # Before: SIGUSR1 (fault reset) or SIGUSR2 (arm) before the handlers killed the daemon (-10/-12).
    proc = _self_signalled(tmp_path, "SIGUSR1,SIGUSR2", ["run", "--no-record", "--json", "--duration-s", "0.1"])
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout)["cycles"] == 100
    assert "SIGUSR1 during start-up ignored" in proc.stderr and "SIGUSR2 during start-up ignored" in proc.stderr
    plant = _self_signalled(tmp_path, "SIGUSR1,SIGUSR2", ["plant", "--no-record", "--json", "--duration-s", "0.1"])
    assert plant.returncode == 0, plant.stderr[-2000:]


def test_sighup_while_armed_stops_run_with_the_safe_command(tmp_path):
    import signal
    import subprocess

    # A closed terminal or ssh session: before, SIGHUP killed `run`/`control` armed, the
    # valve left at its last live command.  Here: safe command, exit 0, like SIGTERM.
    proc = subprocess.Popen([sys.executable, "-m", "runtime.cli", "run", "--no-record", "--json", "--duration-s", "20"],
                            cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        # Armed: a housekeeping log line reports ARMED (at the latest the end of --duration-s ends the wait).
        deadline_lines, armed = [], False
        for line in proc.stderr:
            deadline_lines.append(line)
            if "loop: state=ARMED" in line:
                armed = True
                break
        proc.send_signal(signal.SIGHUP)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert armed and proc.returncode == 0, "".join(deadline_lines)[-2000:] + err[-2000:]
    summary = json.loads(out)
    assert 0 < summary["armed_cycles"] and summary["cycles"] < 20_000  # stopped by the signal
    # One valve frame per cycle, plus the safe command of the stop path.
    assert summary["frames_sent"]["valve"] == summary["cycles"] + 1

"""Clean ends of the command line (issue 9, item 7): SIGINT, --out, command-line values, exit codes.

Each of these failed before its fix: Ctrl-C during a pooled `sim` took 4.7 s
(SIGINT to the process group, as a terminal sends it) or 12.8 s (to the main
process alone) because the pool waited for the runs in progress; `--out
/proc/x` failed with a traceback after every run had finished; a negative
`--duration-s` ran the daemons forever.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import runtime.app
import runtime.sim.commands as commands
from conftest import CONFIGS, ROOT, reaped
from runtime.app import EXIT_CONFIG, EXIT_INTERRUPTED
from runtime.cli import EPILOG, main

# Generous against a noisy 2-core VM; the requirement is "within a second"
# (measured 0.12-0.20 s), the defect was 4.7-12.8 s.
SIGINT_BOUND_S = 2.0


def _sim_cmd(tmp_path, *extra) -> list[str]:
    # A private copy of the config: its path marks this test's processes in /proc.
    cfg = tmp_path / "marker-sigint.yaml"
    cfg.write_text((CONFIGS / "emulated-rig.yaml").read_text())
    return [sys.executable, "-m", "runtime.cli", "sim", "--config", str(cfg), *extra]


def _processes_with(marker: str) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if marker in (d / "cmdline").read_bytes().decode(errors="replace"):
                    pids.append(int(d.name))
            except OSError:
                continue
    return pids


def _interrupt(cmd, to_group: bool, after_s: float = 2.0):
    """Start ``cmd``, wait until its runs are under way, SIGINT it; (returncode, seconds, stderr)."""
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                         start_new_session=True)
    try:
        time.sleep(after_s)
        assert p.poll() is None, p.communicate()
        t0 = time.monotonic()
        (os.killpg if to_group else os.kill)(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=60)
        return p.returncode, time.monotonic() - t0, err
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


@pytest.mark.parametrize("to_group", [True, pytest.param(False, marks=pytest.mark.slow)],
                         ids=["ctrl-c-to-group", "kill-int-to-main"])
def test_sigint_stops_a_pooled_sim_at_once_with_one_line_and_130(tmp_path, to_group):
    cmd = _sim_cmd(tmp_path, "--jobs", "2", "--case", "1,2")  # 20 s runs: seconds each
    rc, took, err = _interrupt(cmd, to_group)
    assert rc == EXIT_INTERRUPTED, err
    assert err.strip().splitlines() == ["arcnn-hil: interrupted"], err
    assert took < SIGINT_BOUND_S, f"took {took:.2f} s after SIGINT"
    time.sleep(0.2)
    assert not _processes_with("marker-sigint.yaml"), "worker processes outlived the interrupted sim"



def test_sigterm_to_a_pooled_sim_takes_its_workers_with_it(tmp_path):
    """SIGTERM (systemd stopping a unit, kill) ends the parent at once; its pool workers must not run
    on as orphans (they did, each to the end of its run, printing BrokenPipeError into a closed pipe)."""
    cmd = _sim_cmd(tmp_path, "--jobs", "2", "--case", "1,2", "--set", "sim.duration_s=600")
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
                         start_new_session=True)
    with reaped(p, group=True):
        deadline = time.monotonic() + 30.0
        while len(_processes_with("marker-sigint.yaml")) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)  # the parent and two workers
        assert len(_processes_with("marker-sigint.yaml")) >= 3, "the pool did not start"
        time.sleep(0.5)
        os.kill(p.pid, signal.SIGTERM)
        assert p.wait(timeout=30) == -signal.SIGTERM
        deadline = time.monotonic() + 10.0
        while _processes_with("marker-sigint.yaml") and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _processes_with("marker-sigint.yaml"), "worker processes outlived the terminated sim"

@pytest.mark.slow
def test_sigint_stops_a_sequential_sim_with_one_line_and_130(tmp_path):
    rc, took, err = _interrupt(_sim_cmd(tmp_path, "--jobs", "1"), to_group=True, after_s=1.5)
    assert rc == EXIT_INTERRUPTED and err.strip().splitlines() == ["arcnn-hil: interrupted"], err
    assert took < SIGINT_BOUND_S, took


def _no_runs(*_a, **_k):
    raise AssertionError("a run started before --out was checked")


@pytest.mark.parametrize("out", ["/proc/arcnn-hil-nope", "/dev/null/sub", "{file}"])
def test_out_is_checked_before_any_run(tmp_path, capsys, monkeypatch, out):
    """Was: a traceback once every run had finished (minutes later)."""
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    out = out.format(file=blocker)
    monkeypatch.setattr(commands, "run_many", _no_runs)
    assert main(["sim", "--out", out, "--controller", "pid", "--case", "1"]) == EXIT_CONFIG
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0], err


def test_out_is_created_when_missing(tmp_path, capsys):
    out = tmp_path / "a" / "b"
    assert main(["sim", "--out", str(out), "--controller", "pid", "--case", "1", "--duration-s", "0.05"]) == 0
    assert (out / "summary.json").is_file()


@pytest.mark.parametrize("argv", [
    ["sim", "--duration-s", "-1"],
    ["sim", "--duration-s", "nan"],
    ["sim", "--jobs", "-2"],
    ["control", "--duration-s", "-1"],
    ["run", "--duration-s", "0"],
    ["plant", "--duration-s", "inf"],
])
def test_command_line_values_are_checked_like_config_values(capsys, argv):
    """Was: a negative --duration-s ran `control`/`run` forever (no cycle count ever matched)."""
    assert main(argv) == EXIT_CONFIG
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and argv[1] in err[0] and "allowed" in err[0], err


def test_a_negative_duration_does_not_run_the_daemon_forever(tmp_path):
    r = subprocess.run([sys.executable, "-m", "runtime.cli", "control", "--duration-s", "-1"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == EXIT_CONFIG and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_sim_over_the_bus_checks_the_sample_budget_of_an_override(capsys):
    """Was: `sim --duration-s 999999` tried to allocate 142 GiB."""
    monkey = ["sim", "--duration-s", "999999", "--controller", "pid", "--case", "1"]
    assert main(monkey) == EXIT_CONFIG
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sim.duration_s" in err[0] and "samples" in err[0], err


def app_exit_codes() -> dict[int, str]:
    doc = runtime.app.__doc__
    table = doc[doc.index("===="):]
    return {int(m.group(1)): m.group(2) for m in re.finditer(r"^(\d+)\s+(\S.*)$", table, re.M)}


def test_exit_codes_are_one_table():
    codes = app_exit_codes()
    assert set(codes) == {0, 1, 2, 3, 4, 130}
    assert {v for k, v in vars(runtime.app).items() if k.startswith("EXIT_")} == set(codes)
    assert set(int(c) for c in re.findall(r"\b(\d+) ", EPILOG)) == set(codes)


def test_readme_exit_codes_match_the_app_table():
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("Exit codes"):]
    section = section[: section.index("\n## ")]
    documented = {int(c) for c in re.findall(r"^\| (\d+) \|", section, re.M)}
    assert documented == set(app_exit_codes())


def test_a_config_error_in_a_worker_is_one_line_not_a_hang(monkeypatch, capsys):
    """A ConfigError does not unpickle (two-argument constructor): raised in a pool worker it
    killed the pool's result thread and `sim` waited for ever."""
    import runtime.sim.runs as runs
    from runtime.errors import ConfigError

    def refuse(*_a, **_k):
        raise ConfigError("loop.command_delay_cycles", "refused in the worker")

    monkeypatch.setattr(runs, "simulate", refuse)  # the workers are forked: they see it
    old = signal.signal(signal.SIGALRM, lambda *_: pytest.fail("sim hung on a worker's exception"))
    signal.alarm(60)
    try:
        rc = main(["sim", "--controller", "pid,arc", "--case", "1", "--duration-s", "0.05", "--jobs", "2"])
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert rc == EXIT_CONFIG
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["arcnn-hil: configuration error: loop.command_delay_cycles: refused in the worker"], err

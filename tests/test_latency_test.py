"""latency-test: logic on a FakeClock, one very short real run (structure only)."""
from __future__ import annotations

import argparse
import copy
import gc
import json
import os
import sys

import pytest

from runtime.config.schema import ConfigError
from runtime.rt.latency_test import REPORT_SCHEMA, format_report, register, run_latency_test, verdict
from runtime.rt.pacer import FakeClock, LoopConfig

P = 1_000_000


def test_fake_clock_run_is_exact():
    r = run_latency_test(1000, 0.5, clock=FakeClock())
    assert r["schema"] == REPORT_SCHEMA and set(r) == {"schema", "test", "realtime", "loop", "verdict"}
    loop = r["loop"]
    assert loop["cycles"] == 500 and loop["missed_total"] == 0 and loop["elapsed_s"] == 0.5
    assert r["realtime"] == [] and r["test"]["clock"] == "injected"
    assert r["verdict"]["band"] == "good"
    json.dumps(r)


def test_work_stalls_and_overruns_are_attributed():
    clock = FakeClock()

    def work(cycle):
        clock.advance(100_000)
        if cycle == 100:
            clock.advance(2_500_000)  # own overrun: arrives 1.6 ms late, 1 skipped
        if cycle == 200:
            clock.stall(3_500_000)  # off-CPU: the machine; arrives 2.6 ms late, 2 skipped

    r = run_latency_test(1000, 1.0, clock=clock, work=work)
    loop = r["loop"]
    assert (loop["missed_own"], loop["missed_stall"], loop["stall_events"]) == (1, 2, 1)
    assert loop["overruns_own"] == 1 and loop["overruns_stall"] == 1
    assert loop["cycles"] + loop["missed_total"] == 1000
    assert loop["compute_us"]["max"] == pytest.approx(3600.0, rel=0.02)
    text = format_report(r)
    assert "own overrun 1" in text and "machine stall 2 in 1 stall(s)" in text
    assert "compute (work)" in text and "verdict: GOOD" in text


def test_long_stall_is_unfit():
    clock = FakeClock()
    r = run_latency_test(1000, 1.0, cfg=LoopConfig(stall_fault_s=0.1), clock=clock,
                         work=lambda c: clock.stall(150 * P) if c == 10 else None)
    assert r["verdict"]["band"] == "unfit" and r["loop"]["faults"] == ["stall"]


def test_sleep_overshoot_beyond_margin_shows_in_scheduling_latency():
    r = run_latency_test(1000, 0.2, cfg=LoopConfig(spin_margin_s=0.0), clock=FakeClock(sleep_overshoot_ns=30_000))
    s = r["loop"]["sched_latency_us"]
    assert s["p50"] == pytest.approx(30.0, rel=0.02) and r["verdict"]["band"] == "usable"


def _report(p99, mx, count=1000, stall_us=0.0):
    base = run_latency_test(1000, 0.01, clock=FakeClock())
    r = copy.deepcopy(base)
    r["loop"]["sched_latency_us"].update(p99=p99, max=mx, count=count)
    r["loop"]["longest_stall_us"] = stall_us
    return r


@pytest.mark.parametrize(
    "p99, mx, count, stall_us, band",
    [
        (5.0, 50.0, 1000, 0.0, "good"),
        (10.0, 100.0, 1000, 0.0, "good"),
        (10.0, 101.0, 1000, 0.0, "usable"),
        (40.0, 450.0, 1000, 0.0, "usable"),
        (40.0, 600.0, 1000, 0.0, "poor"),
        (80.0, 100.0, 1000, 0.0, "poor"),
        (5.0, 50.0, 1000, 600_000.0, "unfit"),
        (None, None, 0, 0.0, "no-data"),
    ],
)
def test_verdict_bands(p99, mx, count, stall_us, band):
    assert verdict(_report(p99, mx, count, stall_us))["band"] == band


def test_bad_arguments():
    with pytest.raises(ConfigError):
        run_latency_test(0, 1.0, clock=FakeClock())
    with pytest.raises(ConfigError):
        run_latency_test(1e6, 1.0, clock=FakeClock())  # period below the 50 µs floor
    with pytest.raises(ConfigError):
        run_latency_test(1000, 0, clock=FakeClock())


def test_progress_callback_runs_on_housekeeping_thread():
    import threading

    seen = []
    ticked = threading.Event()
    loop_thread = threading.get_ident()
    threads = []

    def progress(s):
        seen.append(s)
        threads.append(threading.get_ident())
        ticked.set()

    # The loop's work waits (in real time) for the first progress tick, so
    # the housekeeping thread is known to have run while the loop was going.
    def work(cycle):
        if cycle == 10:
            assert ticked.wait(5.0), "no progress tick within 5 s"

    r = run_latency_test(1000, 0.05, clock=FakeClock(), work=work, progress=progress,
                         progress_interval_s=0.001)
    assert r["loop"]["cycles"] == 50
    assert seen and all(s["cycles"] <= 50 for s in seen)
    assert loop_thread not in threads


def test_short_real_run_structure_and_restore():
    before = (os.sched_getscheduler(0), sorted(os.sched_getaffinity(0)), sys.getswitchinterval(), gc.isenabled())
    r = run_latency_test(1000, 0.2, cfg=LoopConfig(lock_memory=False))
    after = (os.sched_getscheduler(0), sorted(os.sched_getaffinity(0)), sys.getswitchinterval(), gc.isenabled())
    assert after == before  # the process is put back as it was
    assert r["test"]["clock"] == "monotonic"
    names = [it["name"] for it in r["realtime"]]
    assert names == ["rt_kernel", "sched_fifo", "cpu_affinity", "mlockall", "gc_freeze", "gil_switch_interval"]
    assert all(isinstance(it["granted"], bool) for it in r["realtime"])
    loop = r["loop"]
    assert loop["cycles"] >= 1 and loop["cycles"] + loop["missed_total"] >= 200
    assert loop["wake_latency_us"]["count"] == loop["cycles"]
    assert r["verdict"] == verdict(r)  # the band is the one the measured figures give
    assert "verdict:" in format_report(r)
    json.dumps(r)


def _parser():
    ap = argparse.ArgumentParser(prog="arcnn-hil")
    sub = ap.add_subparsers(dest="command")
    register(sub)
    return ap


def test_cli_arguments():
    a = _parser().parse_args(["latency-test"])
    assert (a.rate_hz, a.duration_s, a.json, a.priority, a.cpu, a.spin_margin_us) == (1000.0, 60.0, False, None, None, None)
    a = _parser().parse_args(["latency-test", "--rate-hz", "2000", "--duration-s", "5", "--json",
                              "--priority", "0", "--cpu", "1,3", "--spin-margin-us", "150"])
    assert (a.rate_hz, a.duration_s, a.json, a.priority, a.cpu, a.spin_margin_us) == (2000.0, 5.0, True, 0, (1, 3), 150.0)
    assert callable(a.func)


def test_cli_json_run(capsys):
    a = _parser().parse_args(["latency-test", "--json", "--duration-s", "0.05", "--priority", "0"])
    rc = a.func(a)
    out = capsys.readouterr().out
    r = json.loads(out)
    assert r["schema"] == REPORT_SCHEMA and rc == (0 if r["verdict"]["band"] in ("good", "usable") else 4)  # EXIT_CHECK
    assert r["test"]["rt_priority"] == 0


def test_cli_bad_config(capsys):
    a = _parser().parse_args(["latency-test", "--rate-hz", "100", "--spin-margin-us", "20000"])
    assert a.func(a) == 2
    assert "spin_margin_s" in capsys.readouterr().err


@pytest.mark.parametrize("argv, option", [
    (["--work-us", "nan"], "--work-us"),          # was a ValueError traceback
    (["--work-us", "inf"], "--work-us"),          # was an OverflowError traceback
    (["--work-us", "-1"], "--work-us"),
    (["--duration-s", "1e300"], "--duration-s"),  # was an OverflowError traceback
    (["--duration-s", "nan"], "--duration-s"),
    (["--rate-hz", "1e9"], "--rate-hz"),          # was named loop.period_s, in seconds
    (["--rate-hz", "2"], "--rate-hz"),            # was named loop.stall_fault_s
    (["--rate-hz", "nan"], "--rate-hz"),
    (["--priority", "100"], "--priority"),
    (["--cpu", "-1"], "--cpu"),
])
def test_cli_bad_option_is_one_line_naming_it_with_its_range(argv, option, capsys):
    from runtime.cli import main

    assert main(["latency-test", "--duration-s", "0.05", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f": {option}" in err[0] and ("allowed" in err[0] or "must" in err[0]), err


def test_cli_huge_work_is_refused_not_a_hang():
    import subprocess

    # Before the bound, 1e300 µs of work in the first cycle never ended.
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "latency-test", "--duration-s", "0.05",
                           "--work-us", "1e300"], capture_output=True, text=True, timeout=20)
    assert proc.returncode == 2 and "--work-us" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr

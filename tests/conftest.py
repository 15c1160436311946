import contextlib
import dataclasses
import os
import signal
from pathlib import Path

import pytest

from drivers.bus import live_links
from runtime.config.tree import load_config

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"


def pytest_collection_modifyitems(config, items):
    """Markers by what a test needs: ``netns`` (a private network namespace), ``vcan`` (SocketCAN)."""
    for item in items:
        if "namespace" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.netns)
        if "socketcan" in item.nodeid.lower() or "vcan" in item.nodeid.lower():
            item.add_marker(pytest.mark.vcan)


@pytest.fixture(scope="session", autouse=True)
def records_under_tmp(tmp_path_factory):
    """Daemons the tests start record by default: under a temporary directory, not ./runs."""
    import os

    os.environ.setdefault("ARCNN_HIL_RECORD_DIR", str(tmp_path_factory.mktemp("records")))


@pytest.fixture(autouse=True)
def no_link_left_open():
    """Fail any test that leaves a CAN link (or a virtual / arcnn_inproc channel) open."""
    from can.interfaces import virtual

    from drivers import inproc

    before_links = set(map(id, live_links()))
    before = set(virtual.channels) | set(inproc.channels)
    yield
    leaked = [link for link in live_links() if id(link) not in before_links and not link.closed]
    leaked_channels = (set(virtual.channels) | set(inproc.channels)) - before
    for link in leaked:
        link.close()
    if leaked or leaked_channels:
        pytest.fail(f"test left links open: {leaked} / in-process channels {sorted(map(str, leaked_channels))}")


@pytest.fixture(scope="module")
def namespace():
    """A private network namespace can be made: the only place udp_multicast may run."""
    from netns import netns_available

    pytest.importorskip("msgpack", reason="udp_multicast needs msgpack (python-can[multicast] extra) - not installed")
    ok, why = netns_available()
    if not ok:
        pytest.skip(f"no private network namespace, and udp_multicast may only run inside one: {why}")


@pytest.fixture(scope="session")
def rig_cfg():
    return load_config(CONFIGS / "emulated-rig.yaml")


@pytest.fixture(scope="session")
def paper_cfg():
    return load_config(CONFIGS / "paper.yaml")


def replace_path(cfg, path: str, value):
    """``dataclasses.replace`` through a dotted path of frozen dataclasses."""
    head, _, rest = path.partition(".")
    if not rest:
        return dataclasses.replace(cfg, **{head: value})
    return dataclasses.replace(cfg, **{head: replace_path(getattr(cfg, head), rest, value)})


@pytest.fixture(scope="session")
def rt_run(tmp_path_factory):
    """One 2 s `arcnn-hil run` (case 2) and its record, shared by the record, replay and report tests:
    ``(record folder, the run's JSON summary)``."""
    import json
    import subprocess
    import sys

    base = tmp_path_factory.mktemp("rt_run")
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "run", "--duration-s", "2", "--case", "2",
                           "--record", str(base), "--json"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (path,) = [p for p in base.iterdir() if p.is_dir()]
    return path, json.loads(proc.stdout)


@contextlib.contextmanager
def reaped(proc, group: bool = False):
    """``proc`` (a Popen) is gone when the block is left, however: SIGKILLed if still running (with
    ``group``, its whole session, workers included: one started with ``start_new_session``), and
    waited for."""
    try:
        yield proc
    finally:
        if group:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        elif proc.poll() is None:
            proc.kill()
        proc.wait()


def sigkill_writer_child(script: str, arg, after_s: float = 2.2) -> tuple[int, float]:
    """Run ``python -c script arg`` (it prints ``ready``, then ``count wall_time`` lines as it
    puts), SIGKILL it ``after_s`` later; ``(count put more than 1 s before the kill, kill time)``."""
    import subprocess
    import sys
    import time

    child = subprocess.Popen([sys.executable, "-c", script, str(arg)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    with reaped(child):
        assert child.stdout.readline().strip() == "ready"
        time.sleep(after_s)
        t_kill = time.time()
        os.kill(child.pid, signal.SIGKILL)
        progress, _ = child.communicate(timeout=10)
    must = max((int(n) for n, t in (line.split() for line in progress.splitlines()) if float(t) < t_kill - 1.0),
               default=0)
    return must, t_kill

import dataclasses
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

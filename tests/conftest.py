import dataclasses
from pathlib import Path

import pytest

from runtime.config.tree import load_config

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"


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

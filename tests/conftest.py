import dataclasses
from pathlib import Path

import pytest

from runtime.config import load_config

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"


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

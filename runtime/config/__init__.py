"""Configuration: YAML into typed, frozen dataclasses, validated once at start-up.

- :mod:`runtime.config.schema`: the generic builder (types, ranges, unknown keys).
- :mod:`runtime.config.tree`: the whole tree (:class:`Config`) and its only
  reader, :func:`load_config`.

Floor 2: may import the control maths, the plant model's and drivers'
config types and :mod:`runtime.frames`; never the node, the simulator or
the daemons.  ``from runtime.config import load_config`` works; the tree is
imported on first use, so :mod:`runtime.config.schema` alone stays light.
"""
from __future__ import annotations

from typing import Any

_LAZY = {"Config": "runtime.config.tree", "load_config": "runtime.config.tree",
         "DEFAULT_CONFIG": "runtime.config.tree", "CONFIG_DIR": "runtime.config.tree",
         "ConfigError": "runtime.errors"}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'runtime.config' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value

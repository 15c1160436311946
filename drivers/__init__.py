"""CAN driver layer: the only package in the project that imports :mod:`can`.

Nothing above ``drivers/`` sees a ``can.Message``.  The contract is::

    link.send(can_id, data: bytes) -> bool
    link.recv(timeout_s) -> (can_id, data: bytes, t_rx_ns) | None

plus codecs that turn physical values into payload bytes and back
(:mod:`drivers.layout`) and an end-to-end checker per received frame
(:mod:`drivers.e2e`).

Modules
-------
``drivers.dbc``     a small DBC reader (no cantools at run time)
``drivers.layout``  ``configs/frames.yaml`` + DBC -> precompiled ``FrameCodec`` s
``drivers.e2e``     CRC-8 SAE J1850, ``E2EChecker`` (AUTOSAR E2E profile 1-like)
``drivers.bus``     ``BusConfig``, ``open_link`` -> ``CanLink``, bus-load budget

Set-up errors are raised (hierarchy below); loop-path methods return a status
or ``False``/``None`` and never raise.  The tree::

    Exception
     └── DriverError                 any set-up failure in drivers/
          ├── BusOpenError           can.Bus(...) failed (interface, channel in the message)
          ├── LayoutError            DBC / frames.yaml unreadable or inconsistent
          ├── BusLoadError           the frame schedule exceeds bus.bus_load_limit_pct
          └── DriverConfigError      a config dataclass's cross-field check failed;
                                     also a ValueError, carries ``key_path`` like
                                     runtime.config.schema.ConfigError so the lead's
                                     loader can re-raise it with the section prefix

The heavy submodules are imported lazily, so ``import drivers`` (e.g. for the
exceptions) does not import python-can.
"""
from __future__ import annotations

from typing import Any

__all__ = [
    "DriverError",
    "BusOpenError",
    "LayoutError",
    "BusLoadError",
    "DriverConfigError",
    # lazily re-exported
    "BusConfig",
    "CanLink",
    "open_link",
    "bus_load_pct",
    "check_bus_load",
    "LayoutConfig",
    "FrameLayout",
    "FrameCodec",
    "load_layout",
    "E2EConfig",
    "E2EChecker",
    "E2EStatus",
    "crc8_j1850",
]


class DriverError(Exception):
    """Base class of every set-up error raised by ``drivers/``."""


class BusOpenError(DriverError):
    """The CAN interface could not be opened (the message names interface and channel)."""


class LayoutError(DriverError):
    """The DBC file or the frame mapping is unreadable, incomplete or inconsistent."""


class BusLoadError(DriverError):
    """The configured frame schedule needs more of the bus than ``bus_load_limit_pct``."""

    def __init__(self, message: str, load_pct: float, limit_pct: float):
        super().__init__(message)
        self.load_pct = load_pct
        self.limit_pct = limit_pct


class DriverConfigError(DriverError, ValueError):
    """A cross-field rule of a drivers/ config dataclass failed in ``__post_init__``.

    ``key_path`` is relative to the section (``"data_bitrate"``), as with
    ``runtime.config.schema.ConfigError``; the loader prefixes the section name.
    """

    def __init__(self, key_path: str, message: str):
        self.key_path = key_path
        self.message = message
        super().__init__(f"{key_path}: {message}" if key_path else message)


_LAZY = {
    "BusConfig": "drivers.bus",
    "CanLink": "drivers.bus",
    "open_link": "drivers.bus",
    "bus_load_pct": "drivers.bus",
    "check_bus_load": "drivers.bus",
    "LayoutConfig": "drivers.layout",
    "FrameLayout": "drivers.layout",
    "FrameCodec": "drivers.layout",
    "load_layout": "drivers.layout",
    "E2EConfig": "drivers.e2e",
    "E2EChecker": "drivers.e2e",
    "E2EStatus": "drivers.e2e",
    "crc8_j1850": "drivers.e2e",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'drivers' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value

"""Config section ``bus`` without python-can: :class:`BusConfig` and the interface names.

Split from :mod:`drivers.bus` so that loading and checking a configuration
(``arcnn-hil check-config``, ``--help``, the daemons' start-up before a bus is
opened) does not import python-can (about 0.1 s of CPU).  ``from drivers.bus
import BusConfig`` still works.

Interface names are checked against python-can's built-in backends (a static
copy of ``can.interfaces.BACKENDS`` of python-can 4.6; tests/test_import_time.py
compares it with the installed python-can) plus the ``can.interface`` entry
points, which are read with :mod:`importlib.metadata` only when a name is not
a built-in one, as python-can itself reads them.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from drivers import DriverConfigError

__all__ = ["BusConfig", "INTERFACES", "BUILTIN_INTERFACES", "INPROC_INTERFACE", "IN_PROCESS_INTERFACES",
           "interface_names"]

#: python-can 4.6's own backends (``can.interfaces.BACKENDS`` before entry points).
BUILTIN_INTERFACES: frozenset[str] = frozenset({
    "canalystii", "cantact", "etas", "gs_usb", "iscan", "ixxat", "kvaser", "neousys", "neovi", "nican",
    "nixnet", "pcan", "robotell", "seeedstudio", "serial", "slcan", "socketcan", "socketcand", "systec",
    "udp_multicast", "usb2can", "vector", "virtual",
})

#: The project's in-process bus (drivers/inproc.py, registered as a ``can.interface`` entry point).
INPROC_INTERFACE = "arcnn_inproc"
#: Interfaces that carry frames between objects of one process: what lockstep
#: simulation and ``arcnn-hil run`` may use (``bus.in_process_interface``).
IN_PROCESS_INTERFACES: tuple[str, ...] = (INPROC_INTERFACE, "virtual")

_entry_point_names: frozenset[str] | None = None


def _entry_points() -> frozenset[str]:
    global _entry_point_names
    if _entry_point_names is None:
        from importlib.metadata import entry_points

        _entry_point_names = frozenset(ep.name for ep in entry_points(group="can.interface"))
    return _entry_point_names


def interface_names() -> tuple[str, ...]:
    """Every interface name python-can would accept here, sorted (reads the entry points)."""
    return tuple(sorted(BUILTIN_INTERFACES | _entry_points()))


class _InterfaceChoices:
    """The ``choices`` of ``bus.interface`` for :func:`runtime.config.schema.build`,
    evaluated lazily: a built-in name is accepted without reading entry points."""

    def __contains__(self, name: object) -> bool:
        return name in BUILTIN_INTERFACES or name == INPROC_INTERFACE or name in _entry_points()

    def __iter__(self) -> Iterator[str]:
        return iter(interface_names())

    def __len__(self) -> int:
        return len(interface_names())

    def __repr__(self) -> str:
        return f"InterfaceChoices({list(self)})"


#: Interface names a :class:`BusConfig` accepts (lazy; ``list(INTERFACES)`` reads the entry points).
INTERFACES = _InterfaceChoices()

_RESERVED_KWARGS = frozenset({
    "interface", "bustype", "channel", "bitrate", "fd", "data_bitrate",
    "receive_own_messages", "can_filters", "ignore_config", "config_context",
    "ignore_rx_error_frames",  # bus-off and error-passive are only seen in error frames
})


@dataclass(frozen=True)
class BusConfig:
    """Config section ``bus``: which CAN interface and how to use it.

    ``send_timeout_s`` bounds every send (``CanLink.send``'s default).
    ``bus_load_limit_pct`` is the start-up budget :func:`drivers.bus.check_bus_load`
    enforces.  ``kwargs`` are extra python-can keyword arguments for the
    interface (e.g. ``{rx_queue_size: 64}`` for ``virtual``).

    ``in_process_interface`` is the bus of the commands that put both nodes in
    one process, whatever ``interface`` says (that one is for the daemons):
    lockstep simulation (``arcnn-hil sim`` over the bus) and ``arcnn-hil run``.
    ``arcnn_inproc`` (default) is the project's own bus (drivers/inproc.py);
    ``virtual`` is python-can's, several times the cost per frame
    (benchmarks/bench_bus.py), kept to compare.
    """

    interface: str = field(default="virtual", metadata={"choices": INTERFACES})
    channel: str = "arcnn0"
    bitrate: int = field(default=1_000_000, metadata={"range": (10_000, 1_000_000)})
    fd: bool = False
    data_bitrate: int | None = field(default=None, metadata={"range": (100_000, 12_000_000)})
    send_timeout_s: float = field(default=1e-3, metadata={"range": (1e-6, 1.0)})
    bus_load_limit_pct: float = field(default=60.0, metadata={"range": (1.0, 100.0)})
    receive_own_messages: bool = False
    kwargs: dict[str, Any] = field(default_factory=dict)
    in_process_interface: str = field(default=INPROC_INTERFACE, metadata={"choices": IN_PROCESS_INTERFACES})

    def __post_init__(self) -> None:
        # ``interface`` is checked by the config loader (its ``choices``), not here:
        # a hand-made BusConfig may name anything and fail when it is opened.
        if self.data_bitrate is not None and not self.fd:
            raise DriverConfigError("data_bitrate", "only meaningful with fd: true")
        if self.data_bitrate is not None and self.data_bitrate < self.bitrate:
            raise DriverConfigError("data_bitrate", f"{self.data_bitrate} is below the nominal bitrate {self.bitrate}")
        if self.interface == "udp_multicast" and self.receive_own_messages:
            raise DriverConfigError("receive_own_messages", "udp_multicast does not implement it (python-can)")
        if not self.channel:
            raise DriverConfigError("channel", "must not be empty")
        for key in self.kwargs:
            if not isinstance(key, str) or not key.isidentifier():
                raise DriverConfigError(f"kwargs.{key}", "not a keyword argument name")
            if key in _RESERVED_KWARGS:
                raise DriverConfigError(f"kwargs.{key}", "set by the bus section itself; "
                                        "use the field of that name (or it is not configurable)")

    def in_process(self, channel: str) -> BusConfig:
        """This section for an in-process run on ``channel``: ``in_process_interface``, no kwargs."""
        from dataclasses import replace

        return replace(self, interface=self.in_process_interface, channel=channel, kwargs={})

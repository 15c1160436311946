"""The contract every controller meets, and the registry that names them.

A controller never sees hardware (ros2_control's rule): it is handed
measurements and returns a valve command.  :class:`Controller` is the whole
interface the node, the simulator and the recorder use; adding a controller
is one module plus one :func:`register` call in :mod:`runtime.control.registry`.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable


@runtime_checkable
class Controller(Protocol):
    """Sensor sample in, valve command out; pure and real-time safe on :meth:`step`.

    ``signal_names`` lists what the controller contributes to a run record,
    in the order :meth:`signal_values` returns them (so the recorder asks,
    rather than guessing attributes).  ``reference_position`` is the position
    reference of the last step, for the tracking error.
    """

    name: str
    signal_names: tuple[str, ...]
    reference_position: float

    def reset(self, t0: float, position_m: float) -> None:
        """Start the reference at ``t0`` from ``position_m``; restore initial state."""

    def notice_gap(self, periods: int) -> None:
        """``periods`` samples were missed before the next :meth:`step`."""

    def step(self, t: float, x1: float, x2: float, p1: float, p2: float) -> float:
        """Valve command (V) for this sample. Real-time safe."""

    def signal_values(self) -> tuple[float, ...]:
        """The current values of :attr:`signal_names` (allocates one tuple; recorder only)."""


@dataclass(frozen=True)
class ControllerSpec:
    """One registered controller.

    ``config_type`` is the frozen dataclass of its section under
    ``controllers:`` (the section is named ``name``); ``build(cfg, reference,
    period_s)`` makes one from the whole validated configuration tree.
    """

    name: str
    summary: str
    config_type: type
    build: Callable[[Any, Any, float], Controller]


REGISTRY: dict[str, ControllerSpec] = {}


def register(spec: ControllerSpec) -> ControllerSpec:
    if spec.name in REGISTRY:
        raise ValueError(f"controller {spec.name!r} registered twice")
    REGISTRY[spec.name] = spec
    return spec

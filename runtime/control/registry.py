"""The controllers this runtime ships, registered by name.

The registry feeds the configuration schema (one ``controllers.<name>``
section each), the command line's ``--controller`` choices and the
simulator; nothing else lists controller names.
"""
from __future__ import annotations

from runtime.control.arcnn import ArcnnConfig, ArcnnController
from runtime.control.base import REGISTRY, ControllerSpec, register
from runtime.control.pid import PidConfig, PidController


def _arcnn(cfg, reference, period_s):
    return ArcnnController(cfg.controllers.arcnn, cfg.model, reference, period_s, cfg.loop.command_delay_cycles)


def _arc(cfg, reference, period_s):
    return ArcnnController(cfg.controllers.arc_effective(), cfg.model, reference, period_s,
                           cfg.loop.command_delay_cycles)


def _pid(cfg, reference, period_s):
    return PidController(cfg.controllers.pid, reference, period_s)


register(ControllerSpec("arcnn", "adaptive robust control with an RBF disturbance observer", ArcnnConfig, _arcnn))
register(ControllerSpec("arc", "ARCNN without its network (or its own section)", ArcnnConfig, _arc))
register(ControllerSpec("pid", "PID on the position error", PidConfig, _pid))

CONTROLLERS: tuple[str, ...] = tuple(REGISTRY)


def make_controller(cfg, name: str):
    """A fresh controller ``name`` for the configuration tree ``cfg``, tracking its trajectory."""
    from runtime.control.trajectories import Reference, make_trajectory

    try:
        spec = REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; choose from {CONTROLLERS}") from None
    return spec.build(cfg, Reference(make_trajectory(cfg.trajectory)), cfg.loop.period_s)

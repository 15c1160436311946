"""Assembling nodes from a configuration: one place for what lockstep and the daemon share."""
from __future__ import annotations

import os
import time

from drivers.layout import load_layout
from plant_emulator.node import EmulatorNode
from runtime.sim import PlantSide


def layout_for(cfg):
    """The frame layout, with relative paths resolved beside the config file."""
    base = os.path.dirname(cfg.source_path) if cfg.source_path else None
    return load_layout(cfg.layout, base_dir=base)


def controller_rx_ids(layout) -> frozenset:
    return frozenset((layout["position"].can_id, layout["pressure"].can_id))


def emulator_rx_ids(layout) -> frozenset:
    return frozenset((layout["sync"].can_id, layout["valve"].can_id))


def build_emulator(cfg, case: int, link, layout, *, clock_ns=time.monotonic_ns, emulator_cfg=None) -> EmulatorNode:
    """The plant emulator node of ``cfg``; a loop delay above one cycle is emulated inside it."""
    return EmulatorNode(PlantSide(cfg, case), link, layout, emulator_cfg or cfg.emulator, cfg.loop.period_s,
                        clock_ns=clock_ns, e2e=cfg.e2e,
                        extra_command_delay_cycles=max(0, cfg.loop.command_delay_cycles - 1))

"""The plant emulator as a process: `arcnn-hil plant` on the configured bus (an emulated rig)."""
from __future__ import annotations

import dataclasses
import json
import logging
import signal
import threading
import time

from drivers import BusLoadError, BusOpenError
from plant_emulator.node import build_emulator, run_realtime
from runtime.app import EXIT_BUS, EXIT_OK, load
from runtime.frames import emulator_rx_ids
from runtime.rt.daemon import open_configured, setup_logging
from runtime.rt.rtsetup import apply_realtime, format_items, realtime_section
from runtime.rt.sdnotify import Notifier

log = logging.getLogger("arcnn-hil")


def plant_loop_config(cfg):
    """Real-time set-up of the emulator process: the loop's, one priority below the
    controller's, so a plant sharing the controller's machine never pre-empts it."""
    prio = max(0, cfg.loop.rt_priority - 10) if cfg.loop.rt_priority else 0
    return dataclasses.replace(cfg.loop, rt_priority=prio, cpu_affinity=cfg.emulator.cpu_affinity)


def cmd_plant(args) -> int:
    setup_logging(args.verbose)
    cfg = load(args)
    if args.case is not None:
        cfg = dataclasses.replace(cfg, emulator=dataclasses.replace(cfg.emulator, case=args.case))
    try:
        layout, link = open_configured(cfg, emulator_rx_ids)
    except (BusOpenError, BusLoadError) as exc:
        log.error("%s", exc)
        return EXIT_BUS
    node = build_emulator(cfg, cfg.emulator.case, link, layout)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    deadline = time.monotonic() + args.duration_s if args.duration_s else None
    notifier = Notifier.from_env(unset=True)
    notifier.ready(f"emulating case {cfg.emulator.case}, {cfg.emulator.mode} mode")
    log.info("emulator: case %d, %s mode, command timeout %.0f ms", cfg.emulator.case, cfg.emulator.mode,
             cfg.emulator.command_timeout_s * 1e3)
    for item in apply_realtime(plant_loop_config(cfg)):
        (log.info if item.granted or not item.requested else log.warning)("realtime: %s", format_items([item]))
    try:
        with realtime_section():
            run_realtime(node, lambda: stop.is_set() or (deadline is not None and time.monotonic() > deadline))
    finally:
        notifier.stopping()
        link.close()
    summary = {"schema": "arcnn-hil.plant-summary/1", "samples": node.samples,
               "commands_accepted": node.commands.seq, "commands_rejected": node.commands.rejected,
               "commands_lost": node.commands.check.lost, "failsafe_events": node.failsafe_events,
               "state": ["RUNNING", "VALVE_FAILSAFE", "FAULT"][node.state]}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        log.info("emulator stopped: %s", summary)
    return EXIT_OK

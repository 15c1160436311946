"""`arcnn-hil run`: emulator and controller in one process on the in-process bus, in real time."""
from __future__ import annotations

import dataclasses
import logging
import os

from drivers.bus import check_bus_load, open_link
from plant_emulator.node import build_emulator
from runtime.app import EXIT_FAULT, EXIT_OK, load
from runtime.frames import controller_rx_ids, emulator_rx_ids, frame_rates, layout_for
from runtime.node.recorder import emulator_truth, record_columns, significant_bits
from runtime.rt.daemon import ControlLoop, print_summary, setup_logging
from runtime.rt.plantcost import check_plant_budget
from runtime.rt.recording import check_record_target, open_recording

log = logging.getLogger("arcnn-hil")


def cmd_run(args) -> int:
    """Both nodes in one process on the in-process bus: an emulated rig without kernel support."""
    setup_logging(args.verbose)
    cfg = load(args)
    channel = f"arcnn-run-{os.getpid()}"
    bus = cfg.bus.in_process(channel)  # bus.in_process_interface: arcnn_inproc or virtual
    cfg = dataclasses.replace(cfg, bus=bus)
    cfg = dataclasses.replace(cfg, supervisor=dataclasses.replace(cfg.supervisor, auto_enable=True))
    case = args.case or cfg.emulator.case
    check_record_target(cfg, args)
    layout = layout_for(cfg)
    load_pct = check_bus_load(layout, bus, frame_rates(cfg, layout))
    log.info("in-process bus %s %s, load %.1f %% of %d bit/s (limit %.0f %%)", bus.interface, channel, load_pct,
             bus.bitrate, bus.bus_load_limit_pct)
    plant_cost_us = check_plant_budget(cfg, case, log)
    emu_link = open_link(bus, rx_ids=emulator_rx_ids(layout))
    emulator = build_emulator(cfg, case, emu_link, layout)
    ctrl_link = open_link(bus, rx_ids=controller_rx_ids(layout))
    # Both nodes in the loop thread: the emulator handles its frames while the
    # controller waits for sensor data, so no thread wake-up (200-450 µs on a
    # VM whose idle vCPU halts) sits between SYNC and the sensor frames.
    loop = ControlLoop(cfg, args.controller, ctrl_link, layout, peers=[emulator])
    recording = None
    summary = None
    try:
        columns, dtypes = record_columns(loop.control.controller, loop=True, truth=True)
        recording = open_recording(cfg, args, "run", f"run-{args.controller}-case{case}", columns, dtypes, link=ctrl_link,
                                   controller=args.controller, case=case,
                                   significant_bits=significant_bits(columns))
        if recording is not None:
            loop.record_to(recording, truth=emulator_truth(emulator))
        loop.install_signals()
        summary = loop.run(args.duration_s)
        summary["case"] = case
        summary["controller"] = args.controller
        summary["emulator"] = {"samples": emulator.samples, "frames_sent": dict(emulator.tx.counters),
                               "link": emu_link.stats(), "nonfinite_samples": emulator.nonfinite_samples,
                               "model_period_cost_us": plant_cost_us}
        if recording is not None:
            summary["record_path"] = str(recording.path)
    finally:
        ctrl_link.close()
        emu_link.close()
        if recording is not None:
            recording.close(summary)
    print_summary(summary, args.json)
    return EXIT_FAULT if args.fail_on_fault and summary["faults_latched"] else EXIT_OK

"""The plant emulator as a process: `arcnn-hil plant` on the configured bus (an emulated rig)."""
from __future__ import annotations

import dataclasses
import logging
import threading
import time

from drivers import BusLoadError, BusOpenError
from plant_emulator.node import build_emulator, run_realtime
from runtime.app import EXIT_BUS, EXIT_OK, load
from runtime.frames import emulator_rx_ids
from runtime.record import jsonsafe
from runtime.rt.daemon import open_configured, setup_logging
from runtime.rt.housekeeping import Housekeeping
from runtime.rt.plantcost import check_plant_budget
from runtime.rt.recording import check_record_target, open_recording
from runtime.rt import signals
from runtime.rt.rtsetup import apply_realtime, format_items, realtime_section
from runtime.rt.sdnotify import Notifier

log = logging.getLogger("arcnn-hil")


def plant_loop_config(cfg):
    """Real-time set-up of the emulator process: the loop's, one priority below the
    controller's, so a plant sharing the controller's machine never pre-empts it."""
    prio = max(0, cfg.loop.rt_priority - 10) if cfg.loop.rt_priority else 0
    return dataclasses.replace(cfg.loop, rt_priority=prio, cpu_affinity=cfg.emulator.cpu_affinity)


PLANT_COLUMNS = ("t_ns", "t", "sample", "state", "command_v", "true_position_m", "true_velocity_m_s", "true_p1_pa",
                 "true_p2_pa", "valve_input_v", "disturbance_true", "catch_up_periods")
PLANT_DTYPES = ("i8", "f8", "i8", "u1", "f8", "f8", "f4", "f4", "f4", "f4", "f4", "i8")


def plant_summary(node, cfg) -> dict:
    return {"schema": "arcnn-hil.plant-summary/1", "case": cfg.emulator.case, "samples": node.samples,
            "commands_accepted": node.commands.seq, "commands_rejected": node.commands.rejected,
            "commands_lost": node.commands.check.lost, "failsafe_events": node.failsafe_events,
            "state": ["RUNNING", "VALVE_FAILSAFE", "FAULT"][node.state],
            # Samples of a non-finite plant state (integrated past any use): not published.
            "nonfinite_samples": node.nonfinite_samples}


def record_samples(node, recording) -> None:
    """One signal-log row per emulator sample: the truth the sensors were taken from.

    Wraps the node's ``sample`` (an instance attribute, so only this node's);
    the row goes in after the sample, on the emulator's own thread.
    """
    inner = node.sample
    plant = node.plant
    axis, case_fn = plant.axis, plant.case_fn
    put, before = recording.put, recording.before_cycle
    t0 = []

    def sample(now_ns: int, *args, **kwargs) -> None:
        before(None)
        inner(now_ns, *args, **kwargs)
        if not t0:
            t0.append(now_ns)
        y, v, p1, p2 = node.sample_state
        put((now_ns, (now_ns - t0[0]) * 1e-9, node.samples - 1, node.state, node.applied_v, y, v, p1, p2,
             axis.last_valve_input, case_fn(0.0, y, v), node.catch_up_periods))

    node.sample = sample


def cmd_plant(args) -> int:
    setup_logging(args.verbose)
    cfg = load(args)
    if args.case is not None:
        cfg = dataclasses.replace(cfg, emulator=dataclasses.replace(cfg.emulator, case=args.case))
    check_record_target(cfg, args)
    try:
        layout, link = open_configured(cfg, emulator_rx_ids)
    except (BusOpenError, BusLoadError) as exc:
        log.error("%s", exc)
        return EXIT_BUS
    check_plant_budget(cfg, cfg.emulator.case, log)
    node = build_emulator(cfg, cfg.emulator.case, link, layout)
    try:
        recording = open_recording(cfg, args, "plant", f"plant-case{cfg.emulator.case}", PLANT_COLUMNS,
                                   PLANT_DTYPES, link=link, case=cfg.emulator.case)
    except BaseException:
        link.close()
        raise
    keeper = None
    if recording is not None:
        record_samples(node, recording)
        keeper = Housekeeping(lambda: {}, lambda _: recording.tick(lambda: plant_summary(node, cfg)), 1.0,
                              name="arcnn-hil-plant-record").start()
    stop = threading.Event()
    # SIGTERM/SIGINT/SIGHUP stop, also one during start-up; SIGUSR1/SIGUSR2 mean nothing here.
    signals.install(stop.set)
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
        summary = plant_summary(node, cfg)
        if recording is not None:
            keeper.stop()
            summary["record_path"] = str(recording.path)
            summary["recording"] = recording.stats()
            recording.close(summary)
    if args.json:
        print(jsonsafe.dumps(summary, indent=2))  # valid JSON: a non-finite figure is null
    else:
        log.info("emulator stopped: %s", summary)
    return EXIT_OK

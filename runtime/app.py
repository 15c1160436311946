"""What the command line and the daemons share: exit codes, loading and checking the configuration.

Exit codes (stable; scripts and systemd rely on them; README's table is this one):

====  =====================================================================
0     success (for `control`/`plant`/`run`: stopped by SIGTERM/SIGINT/SIGHUP or
      the end of ``--duration-s``)
1     runtime failure (a fault latched and ``--fail-on-fault`` was given)
2     usage or configuration error, layout errors included: nothing was opened
3     the bus could not be opened, or the layout exceeds the bus load limit
4     a checking command's verdict was negative (`latency-test`)
130   interrupted (SIGINT) before the work was done (`sim`, `report`, ...;
      the daemons treat SIGINT as a stop request and exit 0)
====  =====================================================================

Every error of codes 2 and 3 is one line on stderr, ``arcnn-hil:
configuration error: KEY.PATH: what is wrong; allowed ...``, never a
traceback.  :func:`load` is the one entry every subcommand with ``--config``
goes through; it checks everything that can be checked without a bus:
the tree (runtime.config.tree), the command-line values beside it, the
layout and the bus load (:func:`check_layout_and_bus`), and what a
subcommand that drives a valve in real time refuses (:func:`check_for_command`).
"""
from __future__ import annotations

import math
import re

from runtime.errors import ConfigError

EXIT_OK, EXIT_FAULT, EXIT_CONFIG, EXIT_BUS, EXIT_CHECK = 0, 1, 2, 3, 4
EXIT_INTERRUPTED = 130

#: Subcommands that drive a valve (real or emulated) in real time.
REAL_TIME_COMMANDS = ("control", "run")
#: Subcommands that put the configured frames on a bus.
BUS_COMMANDS = ("control", "plant", "run")
#: Longest error excerpt of a driver's message (a DBC line, a path): the line
#: (runtime.errors.MESSAGE_CHARS) must keep room for what is allowed.
_EXCERPT = 150
_DIRS = re.compile(r"(?:/[^\s/:'\"]+)+/(?=[^\s/:'\"]+)")


class BusLoadExceeded(ConfigError):
    """The configured frame schedule needs more of the bus than its limit: exit code 3."""

    exit_code = EXIT_BUS


def one_line(text: str, limit: int = _EXCERPT) -> str:
    """``text`` on one line without directories, at most ``limit`` characters (a driver's message may quote files)."""
    flat = _DIRS.sub("", " ".join(str(text).split()))
    return flat if len(flat) <= limit else flat[: limit - 1] + "…"


def _layout_key(cfg, message: str) -> str:
    if "share CAN ID" in message:
        return "layout.can_ids" if cfg.layout.can_ids else "layout.frames_path"
    if cfg.layout.dbc_path is not None and ("DBC" in message or ".dbc" in message):
        return "layout.dbc_path"
    if "can_ids" in message:
        return "layout.can_ids"
    return "layout.frames_path"


def uses_bus(cfg, args=None) -> bool:
    """Whether this run puts frames on a bus (the bus load then matters)."""
    command = getattr(args, "command", None)
    if command in BUS_COMMANDS:
        return True
    if command == "sim":
        if getattr(args, "direct", False):
            return False
        return bool(getattr(args, "bus", False)) or cfg.sim.transport == "bus"
    return cfg.sim.transport == "bus"


def check_layout_and_bus(cfg, args=None):
    """Load the frame layout and check the bus load; returns ``(layout, load_pct or None)``.

    A layout that cannot be read or is inconsistent (a missing file, two
    frames on one CAN ID, a DBC error) is a :class:`ConfigError` (exit 2);
    a schedule over ``bus.bus_load_limit_pct`` is :class:`BusLoadExceeded`
    (exit 3).  The load is not checked for a run that uses no bus
    (``sim.transport: direct``, ``sim --direct``).  The same function for
    ``check-config`` and every subcommand, before any bus is opened.
    """
    from drivers import BusLoadError, LayoutError
    from drivers.busload import check_bus_load  # no python-can: check-config stays light
    from runtime.frames import frame_rates, layout_for

    try:
        layout = layout_for(cfg)
    except LayoutError as exc:
        message = one_line(exc)
        key = _layout_key(cfg, message)
        allowed = ("one CAN ID per frame" if "share CAN ID" in message else
                   "a readable file, beside the config or in configs/" if "cannot read" in message else
                   "a frames.yaml and DBC that drivers/layout.py accepts")
        raise ConfigError(key, f"{message}; allowed: {allowed}") from None
    if not uses_bus(cfg, args):
        return layout, None
    try:
        load = check_bus_load(layout, cfg.bus, frame_rates(cfg, layout))
    except BusLoadError as exc:
        if cfg.bus.fd:
            raise BusLoadExceeded("bus.fd", "the load of CAN FD is not modelled; allowed: false") from None
        raise BusLoadExceeded("bus.bus_load_limit_pct", f"worst-case load {exc.load_pct:.1f} % of "
                              f"{cfg.bus.bitrate} bit/s exceeds bus_load_limit_pct {exc.limit_pct:g} %; allowed at "
                              "most the limit: a longer loop.period_s or a higher bus.bitrate") from None
    return layout, load


#: Longest ``--duration-s`` (about 31 700 years): beyond it the cycle count and
#: the nanosecond deadline of a duration overflow a float (1e300 was a traceback).
MAX_DURATION_S = 1e12
#: Longest ``status --window-s``: an hour of heartbeats (36 000 at 10 Hz) in its deque.
MAX_WINDOW_S = 3600.0


def check_arguments(args) -> None:
    """Command-line values that share the configuration's rules (key path: the option)."""
    duration = getattr(args, "duration_s", None)
    if duration is not None and not (math.isfinite(duration) and 0.0 < duration <= MAX_DURATION_S):
        raise ConfigError("--duration-s", f"{duration!r}; allowed (0, {MAX_DURATION_S:g}] s")
    window = getattr(args, "window_s", None)
    if window is not None and not (math.isfinite(window) and 0.0 < window <= MAX_WINDOW_S):
        raise ConfigError("--window-s", f"{window!r}; allowed (0, {MAX_WINDOW_S:g}] s")
    jobs = getattr(args, "jobs", None)
    if jobs is not None and jobs < 1:
        raise ConfigError("--jobs", f"{jobs!r}; allowed at least 1")


def check_for_command(cfg, args) -> None:
    """What the subcommands that drive a valve in real time refuse, although a simulation takes it."""
    command = getattr(args, "command", None)
    if command in REAL_TIME_COMMANDS:
        _check_real_time(cfg, args, command)
    if cfg.loop.command_delay_cycles < 1 and uses_bus(cfg, args):
        fix = "run this configuration with --direct" if command == "sim" else "allowed at least 1 on a bus"
        raise ConfigError("loop.command_delay_cycles", f"is 0: no bus can close a loop without delay; {fix}")


def _check_real_time(cfg, args, command: str) -> None:
    if cfg.controllers.valve_unlimited:
        raise ConfigError("controllers.valve_unlimited", "true is for idealised simulation only; `control` "
                          "and `run` drive a valve: allowed false, with each controller's valve_limit_v")
    name = getattr(args, "controller", None)
    if command == "control" and name in ("arcnn", "arc"):
        section = cfg.controllers.arcnn if name == "arcnn" else cfg.controllers.arc_effective()
        key = "arcnn" if name == "arcnn" or cfg.controllers.arc_from_arcnn else "arc"
        if section.adaptation == "direct":
            raise ConfigError(f"controllers.{key}.adaptation", "'direct' is the paper's adaptation, which "
                              "diverges in the loop a CAN rig closes (spec §5); allowed on a rig: 'indirect' "
                              "(see configs/rig.yaml)")


def load(args):
    """The validated configuration named by ``args.config`` (None: the default file) and ``--set`` items.

    Checks everything that needs no bus (see the module docstring); raises
    :class:`ConfigError` (exit 2) or :class:`BusLoadExceeded` (exit 3).
    """
    from runtime.config.tree import load_config

    check_arguments(args)
    cfg = load_config(getattr(args, "config", None), sets=getattr(args, "sets", None) or ())
    check_for_command(cfg, args)
    check_layout_and_bus(cfg, args)
    return cfg


def cmd_check_config(args) -> int:
    import json
    import sys

    from runtime.config.schema import to_dict

    cfg = load(args)
    if args.json:
        json.dump(to_dict(cfg), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        _, load_pct = check_layout_and_bus(cfg, args)
        bus = (f"bus load {load_pct:.1f} % of {cfg.bus.bitrate} bit/s (limit {cfg.bus.bus_load_limit_pct:g} %)"
               if load_pct is not None else "no bus (sim.transport: direct)")
        print(f"{cfg.source_path}: OK ({cfg.name}); layout OK, {bus}")
        for note in real_time_refusals(cfg):
            print(note)
    return EXIT_OK


def real_time_refusals(cfg) -> list[str]:
    """What `control`/`run` would refuse in a configuration a simulation takes (check-config's notes)."""
    import argparse

    from runtime.config.tree import CONTROLLER_NAMES

    refused: dict[str, list[str]] = {}
    for command in REAL_TIME_COMMANDS:
        for name in CONTROLLER_NAMES:
            try:
                check_for_command(cfg, argparse.Namespace(command=command, controller=name))
            except ConfigError as exc:
                refused.setdefault(str(exc), []).append(f"{command} --controller {name}")
    return [f"note: refused by {', '.join(who)}: {why}" for why, who in refused.items()]

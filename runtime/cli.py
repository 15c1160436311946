"""`arcnn-hil`: the one command, with subcommands.

Argument parsing and exit codes only (the codes are in :mod:`runtime.app`).
Each subcommand's code is imported when that subcommand runs, so ``--help``
and ``check-config`` load neither numpy, python-can nor matplotlib beyond
what they need.
"""
from __future__ import annotations

import argparse
import errno
import importlib
import os
import sys

from runtime.app import EXIT_CONFIG, EXIT_FAULT, EXIT_INTERRUPTED, EXIT_OK
from runtime.errors import ConfigError

#: Subcommands whose signals are caught from the first line of main() (runtime.rt.signals).
SIGNAL_GUARDED = ("control", "plant", "run", "status")

EPILOG = ("Exit codes: 0 ok, 1 fault latched (--fail-on-fault), 2 usage/config, 3 bus, "
          "4 check failed, 130 interrupted.")


#: Longest error line: an argument or a path of 100 000 characters was echoed whole.
LINE_CHARS = 400


def _line(text: str, limit: int = LINE_CHARS) -> str:
    return text if len(text) <= limit else text[: limit - 1] + "…"


class OneLineParser(argparse.ArgumentParser):
    """Usage errors in one line on stderr (``arcnn-hil sim: error: ...``), exit 2; ``--help`` as usual."""

    def error(self, message: str):
        self.exit(EXIT_CONFIG, f"{self.prog}: error: {_line(message.splitlines()[0]) if message else 'bad arguments'}"
                               f" (see {self.prog} --help)\n")


def _handler(target: str):
    """``"module:function"``, imported on use."""
    def run(args):
        module, _, name = target.partition(":")
        return getattr(importlib.import_module(module), name)(args)
    return run


def _with_config(sp):
    sp.add_argument("--config", "-c", default=None, help="YAML configuration (default: configs/emulated-rig.yaml)")
    # Checked when the configuration is loaded (runtime.config.yamlsafe), so a bad
    # item is one line with exit 2 like any configuration error.
    sp.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="override one value of the configuration, e.g. --set plant.mass_kg=60 "
                         "(dotted key, YAML value; repeatable, applied in order after the file)")
    return sp


def _daemon_args(sp, controller=True):
    from runtime.control.registry import CONTROLLERS

    _with_config(sp)
    sp.add_argument("--duration-s", type=float, default=None, help="stop after this long (default: run)")
    sp.add_argument("--json", action="store_true", help="print the summary at exit as JSON")
    sp.add_argument("--verbose", "-v", action="store_true")
    rec = sp.add_mutually_exclusive_group()
    rec.add_argument("--record", metavar="DIR", default=None,
                     help="write the run record under DIR (default: record.dir, $STATE_DIRECTORY/records "
                          "under systemd, else ./runs)")
    rec.add_argument("--no-record", action="store_true", help="write no run record")
    if controller:
        sp.add_argument("--controller", default="arcnn", choices=CONTROLLERS)
        sp.add_argument("--fail-on-fault", action="store_true", help="exit 1 if any fault latched")
    return sp


def build_parser() -> argparse.ArgumentParser:
    # Imported here, not at the top: main() guards the daemons' signals before
    # this import (the controllers' modules, ~30 ms) runs.
    from runtime.control.registry import CONTROLLERS

    p = OneLineParser(prog="arcnn-hil", description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG)
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineParser)

    s = _with_config(sub.add_parser("sim", help="closed loop in simulated time, table of results"))
    s.add_argument("--controller", default="all", help=f"{', '.join(CONTROLLERS)}, all, or a comma list")
    s.add_argument("--case", default="all", help="1, 2, 3, 4, all, or a comma list")
    s.add_argument("--json", action="store_true", help="print a JSON list, one object per run")
    s.add_argument("--out", default=None, help="write one run record per run here (DIR/<controller>_case<N>/), "
                   "summary.json and the report (figures, report.html)")
    s.add_argument("--no-report", action="store_true", help="with --out: records only, no figures")
    s.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    t = s.add_mutually_exclusive_group()
    t.add_argument("--direct", action="store_true", help="join plant and controller directly, bypassing the bus")
    t.add_argument("--bus", action="store_true", help="over the in-process CAN bus (the default unless "
                   "the config's sim.transport says direct)")
    s.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    s.add_argument("--duration-s", type=float, default=None, help="override sim.duration_s")
    s.set_defaults(func=_handler("runtime.sim.commands:cmd_sim"))

    sw = _with_config(sub.add_parser(
        "sweep", help="many closed-loop runs: a grid or Monte-Carlo over config keys x controllers x cases",
        description="Grid or Monte-Carlo over configuration keys (dotted paths), times controllers and "
                    "disturbance cases; a table/JSON/CSV of the metrics per run, a summary (pass rate, "
                    "worst case, rank correlation of each parameter with the error) and, with --out, a "
                    "figure. The spec format is in runtime/sim/sweep.py and docs/sweep.md."))
    sw.add_argument("spec", help="the sweep spec (YAML)")
    f = sw.add_mutually_exclusive_group()
    f.add_argument("--json", action="store_true", help="print spec, runs, summary and timing as JSON")
    f.add_argument("--csv", action="store_true", help="print one CSV row per run")
    sw.add_argument("--out", default=None, help="write runs.csv, runs.json, summary.json and sweep.png here")
    sw.add_argument("--jobs", type=int, default=None, help="local worker processes (default: one per core)")
    sw.add_argument("--dask", default=None, metavar="ADDRESS",
                    help="run on an existing Dask distributed scheduler (e.g. tcp://10.0.0.5:8786); "
                         "needs the 'dask' extra, and this package on the workers")
    sw.add_argument("--quiet", "-q", action="store_true", help="no progress bar and no timing line on stderr")
    sw.add_argument("--resume", action="store_true",
                    help="go on with the runs an interrupted sweep kept in --out DIR (runs.partial.jsonl)")
    sw.set_defaults(func=_handler("runtime.sim.sweep:cmd_sweep"))

    rp = sub.add_parser("report", help="figures and one HTML page from a run record or a `sim --out` directory")
    rp.add_argument("dir", help="a record, or a directory of records")
    rp.add_argument("--out", default=None, help="write the figures and report.html here (default: DIR)")
    rp.add_argument("--json", action="store_true", help="print the summary table as JSON")
    rp.add_argument("--no-figures", action="store_true", help="the table only")
    rp.set_defaults(func=_handler("runtime.sim.commands:cmd_report"))

    rr = sub.add_parser("replay", help="a record's sensor frames through the controller node again; compare "
                        "the commands (exit 0 match, 4 diverged)")
    rr.add_argument("dir", help="a run record")
    rr.add_argument("--controller", default=None, choices=CONTROLLERS, help="replay with another controller "
                    "(default: the recorded one)")
    rr.add_argument("--gain", action="append", metavar="KEY=VALUE", help="change a configuration value, "
                    "e.g. controllers.arcnn.k1=300 (repeatable)")
    rr.add_argument("--set", action="append", metavar="KEY=VALUE", help="the same as --gain, for any key")
    rr.add_argument("--atol-v", type=float, default=None, help="absolute command tolerance (V); default: "
                    "bit-exact for lockstep records, 1e-9 for real-time ones")
    rr.add_argument("--rtol", type=float, default=None, help="relative command tolerance (default 1e-9 real time)")
    rr.add_argument("--json", action="store_true", help="print the verdict as JSON")
    rr.set_defaults(func=_handler("runtime.sim.replay:cmd_replay"))

    c = _with_config(sub.add_parser("check-config", help="validate a configuration and exit"))
    c.add_argument("--json", action="store_true", help="print the validated configuration")
    c.set_defaults(func=_handler("runtime.app:cmd_check_config"))

    cc = _daemon_args(sub.add_parser("control", help="the controller daemon on the configured bus"))
    cc.add_argument("--auto-enable", action="store_true", help="arm as soon as inputs are valid")
    cc.set_defaults(func=_handler("runtime.rt.daemon:cmd_control"))
    pl = _daemon_args(sub.add_parser("plant", help="the plant emulator node on the configured bus"), controller=False)
    pl.add_argument("--case", type=int, choices=(1, 2, 3, 4), default=None)
    pl.set_defaults(func=_handler("runtime.rt.plant_daemon:cmd_plant"))
    r = _daemon_args(sub.add_parser("run", help="emulator and controller in one process, in-process bus, real time"))
    r.add_argument("--case", type=int, choices=(1, 2, 3, 4), default=None)
    r.set_defaults(func=_handler("runtime.rt.emulated:cmd_run"))

    st = _with_config(sub.add_parser("status", help="live view of a running controller from its status frames"))
    st.add_argument("--json", action="store_true", help="one JSON line a second (also when stdout is no terminal)")
    st.add_argument("--duration-s", type=float, default=None, help="stop after this long (default: until Ctrl-C)")
    st.add_argument("--window-s", type=float, default=1.0, help="window of the cycle rate and the |e| maximum")
    st.add_argument("--verbose", "-v", action="store_true")
    st.set_defaults(func=_handler("runtime.rt.status:cmd_status"))

    from runtime.rt import latency_test  # standard library only: cheap
    from runtime.sim import robustness  # imports only runtime.app and runtime.errors at the top

    latency_test.register(sub)
    robustness.register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    previous = None
    words = sys.argv[1:] if argv is None else argv
    if next((w for w in words if not w.startswith("-")), None) in SIGNAL_GUARDED:
        from runtime.rt import signals  # standard library only

        # A stop signal from now on ends the daemon cleanly (valve safe, exit 0) even
        # before its loop runs; SIGUSR1/SIGUSR2 before the loop no longer kill it.
        previous = signals.guard_start_up()
    try:
        return _main(argv)
    finally:
        if argv is not None and previous is not None:
            signals.restore(previous)  # an in-process caller (tests) gets its handlers back


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0) if exc.code in (0, None) else EXIT_CONFIG
    try:
        return int(args.func(args) or 0)
    except argparse.ArgumentTypeError as exc:
        print(_line(f"arcnn-hil: error: {exc}"), file=sys.stderr)
        return EXIT_CONFIG
    except ConfigError as exc:
        print(_line(f"arcnn-hil: configuration error: {exc}"), file=sys.stderr)
        return getattr(exc, "exit_code", EXIT_CONFIG)  # runtime.app.BusLoadExceeded: 3
    except KeyboardInterrupt:
        print("arcnn-hil: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK
    except OSError as exc:
        # Output that cannot be written (stdout on a full disk, a closed descriptor, an I/O
        # error): one line, not a traceback, and a failed exit.  Other OS errors are the
        # command's to report; they still show where they came from.
        if exc.errno not in (errno.ENOSPC, errno.EIO, errno.EBADF):
            raise
        where = f" {exc.filename}" if exc.filename else " the output"
        print(_line(f"arcnn-hil: cannot write{where}: {exc.strerror}"), file=sys.stderr)
        try:  # the interpreter flushes stdout at exit: let that not raise again
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return EXIT_FAULT


if __name__ == "__main__":
    sys.exit(main())

"""`arcnn-hil`: the one command, with subcommands.

Exit codes (stable; scripts and systemd rely on them):

====  =====================================================================
0     success (for `control`/`plant`: stopped by SIGTERM/SIGINT)
1     runtime failure (a fault latched the loop and it was told to exit)
2     usage or configuration error: nothing was opened
3     the bus could not be opened, or the layout exceeds the bus load limit
4     acceptance failure reported by a checking command (`sim --check`)
====  =====================================================================
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from runtime.configschema import ConfigError

EXIT_OK, EXIT_FAULT, EXIT_CONFIG, EXIT_BUS, EXIT_CHECK = 0, 1, 2, 3, 4


def _parse_list(text: str, allowed: tuple, kind: type = str) -> list:
    if text == "all":
        return list(allowed)
    items = []
    for part in text.split(","):
        part = part.strip()
        try:
            value = kind(part)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{part!r} is not one of {list(allowed)} or 'all'") from None
        if value not in allowed:
            raise argparse.ArgumentTypeError(f"{part!r} is not one of {list(allowed)} or 'all'")
        items.append(value)
    return items


def add_set_argument(sp) -> None:
    """``--set KEY=VALUE`` (repeatable) beside every ``--config``; checked when the config is loaded."""
    sp.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="override one value of the configuration, e.g. --set plant.mass_kg=60 "
                         "(dotted key, YAML value; repeatable, applied in order after the file)")


def _load(args):
    from runtime.config import load_config

    return load_config(args.config, sets=getattr(args, "sets", None) or ())


def cmd_sim(args) -> int:
    import dataclasses

    from runtime.report import format_table, json_records, write_outputs
    from runtime.sim import CASES, CONTROLLERS

    controllers = _parse_list(args.controller, CONTROLLERS)
    cases = _parse_list(args.case, CASES, int)
    cfg = _load(args)
    if args.duration_s is not None:
        sim = dataclasses.replace(cfg.sim, duration_s=args.duration_s,
                                  steady_start_s=min(cfg.sim.steady_start_s, args.duration_s / 2))
        cfg = dataclasses.replace(cfg, sim=sim)
    transport = "direct" if args.direct else ("bus" if args.bus else cfg.sim.transport)
    if transport == "bus" and cfg.loop.command_delay_cycles < 1:
        raise ConfigError("loop.command_delay_cycles", "is 0: no bus can close a loop without delay; "
                          "run this configuration with --direct")
    runs = [(name, case) for case in cases for name in controllers]
    results = run_many(cfg, runs, transport, args.jobs)
    metrics = [r.metrics for r in results]
    if args.json:
        json.dump(json_records(metrics), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"config {cfg.name} ({cfg.source_path}): Ts = {cfg.loop.period_s * 1e3:g} ms, "
              f"command delay {cfg.loop.command_delay_cycles} cycle(s), transport {transport}")
        print(format_table(metrics))
    if args.out:
        files = write_outputs(results, metrics, Path(args.out))
        print(f"wrote {len(files)} files to {args.out}", file=sys.stderr)
    return EXIT_OK


def _run_one(job):
    from runtime.sim import simulate

    cfg, name, case, transport = job
    return simulate(cfg, name, case, transport=transport)


def run_many(cfg, runs, transport: str, jobs: int | None):
    """Independent runs, in worker processes when there is more than one core to use."""
    import os
    import time

    jobs = jobs or min(len(runs), os.cpu_count() or 1)
    wall0 = time.perf_counter()
    work = [(cfg, name, case, transport) for name, case in runs]
    if jobs <= 1 or len(runs) == 1:
        results = [_run_one(w) for w in work]
    else:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(jobs) as pool:
            results = list(pool.map(_run_one, work))
    print(f"  {len(runs)} run(s) over {transport} in {time.perf_counter() - wall0:.2f} s wall "
          f"({jobs} process(es))", file=sys.stderr)
    return results


def cmd_report(args) -> int:
    """Table and figures again from a `sim --out` directory (other tools wrote or changed it)."""
    from runtime.report import format_table, json_records, read_signals, write_figures
    from runtime.sim import RunResult

    out = Path(args.dir)
    try:
        metrics = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        print(f"arcnn-hil report: {out}/summary.json: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    results = []
    for m in metrics:
        path = out / f"{m['controller']}_case{m['case']}.csv"
        if path.exists():
            results.append(RunResult(m["controller"], m["case"], m.get("transport", "?"), read_signals(path), m))
    if args.json:
        json.dump(json_records(metrics), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(format_table(metrics))
    if not args.no_figures and results:
        files = write_figures(results, out)
        print(f"wrote {len(files)} figures to {out}", file=sys.stderr)
    return EXIT_OK


def cmd_check_config(args) -> int:
    from runtime.configschema import to_dict

    cfg = _load(args)
    if args.json:
        json.dump(to_dict(cfg), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"{cfg.source_path}: OK ({cfg.name})")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="arcnn-hil", description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="Exit codes: 0 ok, 1 fault, 2 usage/config, 3 bus, 4 check failed.")
    sub = p.add_subparsers(dest="command", required=True)

    def with_config(sp):
        sp.add_argument("--config", "-c", default=None,
                        help="YAML configuration (default: configs/emulated-rig.yaml)")
        add_set_argument(sp)
        return sp

    s = with_config(sub.add_parser("sim", help="closed loop in simulated time, table of results"))
    s.add_argument("--controller", default="all", help="arcnn, arc, pid, all, or a comma list")
    s.add_argument("--case", default="all", help="1, 2, 3, 4, all, or a comma list")
    s.add_argument("--json", action="store_true", help="print a JSON list, one object per run")
    s.add_argument("--out", default=None, help="write signals (CSV), summary.json and PNG figures here")
    t = s.add_mutually_exclusive_group()
    t.add_argument("--direct", action="store_true", help="join plant and controller directly, bypassing the bus")
    t.add_argument("--bus", action="store_true", help="over the in-process CAN bus (the default unless "
                   "the config's sim.transport says direct)")
    s.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    s.add_argument("--duration-s", type=float, default=None, help="override sim.duration_s")
    s.set_defaults(func=cmd_sim)

    rp = sub.add_parser("report", help="table and figures again from a `sim --out` directory")
    rp.add_argument("dir")
    rp.add_argument("--json", action="store_true")
    rp.add_argument("--no-figures", action="store_true")
    rp.set_defaults(func=cmd_report)

    c = with_config(sub.add_parser("check-config", help="validate a configuration and exit"))
    c.add_argument("--json", action="store_true", help="print the validated configuration")
    c.set_defaults(func=cmd_check_config)

    for register in _optional_registrations():
        register(sub)
    return p


def _optional_registrations():
    """Subcommands that live beside their code (each module's ``register(subparsers)``)."""
    regs = []
    for mod in ("runtime.latency_test", "runtime.daemon", "plant_emulator.node", "runtime.lockstep"):
        try:
            module = __import__(mod, fromlist=["register"])
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise  # a real missing dependency must not hide a subcommand
            continue
        if hasattr(module, "register"):
            regs.append(module.register)
    return regs


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0) if exc.code in (0, None) else EXIT_CONFIG
    try:
        return int(args.func(args) or 0)
    except argparse.ArgumentTypeError as exc:
        print(f"arcnn-hil: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except ConfigError as exc:
        print(f"arcnn-hil: configuration error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except BrokenPipeError:
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())

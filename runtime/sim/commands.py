"""`arcnn-hil sim` and `arcnn-hil report`: closed-loop runs in simulated time and their outputs."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from runtime.app import EXIT_CONFIG, EXIT_OK, load
from runtime.control.registry import CONTROLLERS
from runtime.errors import ConfigError
from runtime.sim.direct import CASES, RunResult
from runtime.sim.runs import run_many


def parse_list(text: str, allowed: tuple, kind: type = str) -> list:
    """``all`` or a comma list of ``allowed`` values."""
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


def check_out_dir(out: Path) -> None:
    """Create ``out`` (parents too) and prove it writable; :class:`ConfigError` on ``--out`` otherwise."""
    import os
    import tempfile

    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".arcnn-hil-probe-", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigError("--out", f"{str(out)[:200]!r} cannot be created or written ({reason}); "
                          "allowed: a writable directory, created if missing") from None


def cmd_sim(args) -> int:
    import dataclasses

    from runtime.sim.report import format_table, json_records, write_outputs

    controllers = parse_list(args.controller, CONTROLLERS)
    cases = parse_list(args.case, CASES, int)
    cfg = load(args)
    if args.duration_s is not None:
        sim = dataclasses.replace(cfg.sim, duration_s=args.duration_s,
                                  steady_start_s=min(cfg.sim.steady_start_s, args.duration_s / 2))
        cfg = dataclasses.replace(cfg, sim=sim)
    transport = "direct" if args.direct else ("bus" if args.bus else cfg.sim.transport)
    if transport == "bus" and cfg.loop.command_delay_cycles < 1:
        raise ConfigError("loop.command_delay_cycles", "is 0: no bus can close a loop without delay; "
                          "run this configuration with --direct")
    if args.out:
        check_out_dir(Path(args.out))  # before the runs, not after minutes of them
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


def cmd_report(args) -> int:
    """Table and figures again from a `sim --out` directory (other tools wrote or changed it)."""
    from runtime.sim.report import format_table, json_records, read_signals, write_figures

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
            columns, signals = read_signals(path)
            results.append(RunResult(m["controller"], m["case"], m.get("transport", "?"), signals, m,
                                     columns=columns))
    if args.json:
        json.dump(json_records(metrics), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(format_table(metrics))
    if not args.no_figures and results:
        files = write_figures(results, out)
        print(f"wrote {len(files)} figures to {out}", file=sys.stderr)
    return EXIT_OK

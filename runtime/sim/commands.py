"""`arcnn-hil sim` and `arcnn-hil report`: closed-loop runs in simulated time and their outputs."""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from runtime.app import EXIT_CONFIG, EXIT_OK, load
from runtime.control.registry import CONTROLLERS
from runtime.errors import ConfigError
from runtime.record import jsonsafe
from runtime.sim.direct import CASES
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
    import tempfile

    from runtime.sim.record import LISTING_NAME, is_record

    if is_record(out) or (out.parent != out and is_record(out.parent)):
        # DIR/summary.json (the listing) would replace the record's own summary, and the
        # report's figures its figures: a record is not a results folder.
        raise ConfigError("--out", f"{str(out)[:200]!r} is a run record (or inside one); allowed: a "
                          "directory that is not a record (sim writes DIR/summary.json and the report)")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".arcnn-hil-probe-", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigError("--out", f"{str(out)[:200]!r} cannot be created or written ({reason}); "
                          "allowed: a writable directory, created if missing") from None
    listing = out / LISTING_NAME
    if os.path.lexists(listing) and not listing.is_file():
        raise ConfigError("--out", f"{str(listing)[:200]!r} is not a regular file; allowed: a directory whose "
                          "summary.json, if there is one, is a file (sim writes its listing there)")


def check_run_places(out: Path, controllers, cases) -> None:
    """Each run's record goes to ``DIR/<controller>_case<k>`` (the listing and ``report`` find it
    there): something else by that name is refused before the runs, not written beside."""
    from runtime.sim.record import is_record, sim_record_name

    for c in controllers:
        for k in cases:
            p = out / sim_record_name(c, k)
            if os.path.lexists(p) and not is_record(p):
                raise ConfigError("--out", f"{str(p)[:200]!r} exists and is not a run record; allowed: a "
                                  "directory where each run's name is free or an earlier run's record "
                                  "(replaced)")


def cmd_sim(args) -> int:
    import dataclasses

    from runtime.sim.progress import Progress
    from runtime.sim.report import format_table, json_records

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
        check_run_places(Path(args.out), controllers, cases)
    # Records only with --out (the workers write them), wherever record.dir points otherwise.
    out = Path(args.out) if args.out else None
    cfg = dataclasses.replace(cfg, record=dataclasses.replace(cfg.record, dir=str(out) if out else ""))
    runs = [(name, case) for case in cases for name in controllers]
    progress = Progress(len(runs), enabled=False if args.quiet else None)
    try:
        results = run_many(cfg, runs, transport, args.jobs, progress=progress)
    finally:
        progress.close()
    metrics = [r.metrics for r in results]
    if args.json:
        jsonsafe.dump(json_records(metrics), sys.stdout, indent=2)  # a runaway's inf: null
        sys.stdout.write("\n")
    else:
        print(f"config {cfg.name} ({cfg.source_path}): Ts = {cfg.loop.period_s * 1e3:g} ms, "
              f"command delay {cfg.loop.command_delay_cycles} cycle(s), transport {transport}")
        print(format_table(metrics))
    if out is not None:
        from runtime.sim.record import write_listing
        from runtime.sim.report import JSON_KEYS

        # Every run whose record is in DIR: an earlier invocation's too (a partial rerun).
        _, left_out = write_listing(out, json_records(metrics), JSON_KEYS)
        for line in left_out:
            print(f"arcnn-hil sim: warning: {line}", file=sys.stderr)
        n_files = len(metrics)
        if not args.no_report:
            from runtime.sim.record_report import write_report

            n_files += len(write_report(out)["files"])
        print(f"wrote {len(metrics)} record(s) and {n_files - len(metrics)} report file(s) to {out}", file=sys.stderr)
    return EXIT_OK


def cmd_report(args) -> int:
    """Figures and one HTML page from a run record, or a directory of them (`sim --out`)."""
    from runtime.sim.record import LISTING_NAME
    from runtime.sim.record_report import write_report
    from runtime.sim.report import format_table, json_records, metrics_from_json

    path = Path(args.dir)
    try:
        rep = write_report(path, args.out, figures=not args.no_figures)
    except (OSError, ValueError) as exc:  # runtime.sim.record.RecordError is a ValueError
        msg = f"{exc.filename}: {exc.strerror}" if isinstance(exc, OSError) and exc.filename else exc
        print(f"arcnn-hil report: {msg}", file=sys.stderr)
        return EXIT_CONFIG
    for problem in rep["problems"]:
        print(f"arcnn-hil report: warning: {problem}", file=sys.stderr)
    recs = rep["records"]
    order = {name: i for i, name in enumerate(CONTROLLERS)}
    # A sim record whose summary lost its metrics (damaged, hand-edited) is listed from its rows.
    sims = sorted((r for r in recs if not r.real_time and isinstance(r.summary.get("case"), int)
                   and r.controller and "steady_max_error_m" in r.summary),
                  key=lambda r: (r.case or 0, order.get(r.controller, len(order)), r.path.name))
    if args.json:
        if sims and len(sims) == len(recs):
            # A `sim --out` directory: the list `sim --json` printed.
            listing = path / LISTING_NAME
            try:
                data = json.loads(listing.read_text()) if listing.is_file() and len(recs) > 1 else None
            except ValueError:
                data = None
            # The listing's published keys (it adds which record and invocation each run is of).
            data = (json_records(data) if isinstance(data, list) and all(isinstance(e, dict) for e in data)
                    else json_records([r.summary for r in sims]))
        else:
            data = rep["metrics"]
        # Valid JSON also from an old record's NaN / Infinity: null.
        jsonsafe.dump(data, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        if sims:
            try:
                print(format_table([metrics_from_json(r.summary) for r in sims]))
            except (TypeError, ValueError) as exc:  # a hand-edited summary.json: a value of the wrong type
                print(f"arcnn-hil report: warning: a summary.json of {path} holds a value of the wrong type "
                      f"({exc}): its run is listed from its rows", file=sys.stderr)
                sims = []
        listed = {r.path.name for r in sims}
        for m in rep["metrics"]:
            if m["record"] not in listed:
                print(f"{m['record']}: {m['kind']}, {m['rows']} cycles, max |e| {m.get('max_error_m')}, "
                      f"jitter p99 {m.get('jitter_p99_us')} µs, not recorded {m.get('record_dropped')}")
    if rep["files"]:
        print(f"wrote {len(rep['files'])} files to {args.out or path} (page: report.html)", file=sys.stderr)
    return EXIT_OK

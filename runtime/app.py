"""What the command line and the daemons share: exit codes, loading and checking the configuration.

Exit codes (stable; scripts and systemd rely on them):

====  =====================================================================
0     success (for `control`/`plant`/`run`: stopped by SIGTERM/SIGINT or
      the end of ``--duration-s``)
1     runtime failure (a fault latched and ``--fail-on-fault`` was given)
2     usage or configuration error: nothing was opened
3     the bus could not be opened, or the layout exceeds the bus load limit
4     a checking command's verdict was negative (`latency-test`)
130   interrupted (SIGINT) before the work was done
====  =====================================================================
"""
from __future__ import annotations

EXIT_OK, EXIT_FAULT, EXIT_CONFIG, EXIT_BUS, EXIT_CHECK = 0, 1, 2, 3, 4
EXIT_INTERRUPTED = 130


def load(args):
    """The validated configuration named by ``args.config`` (None: the default file) and ``--set`` items."""
    from runtime.config.tree import load_config

    return load_config(args.config, sets=getattr(args, "sets", None) or ())


def cmd_check_config(args) -> int:
    import json
    import sys

    from runtime.config.schema import to_dict

    cfg = load(args)
    if args.json:
        json.dump(to_dict(cfg), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"{cfg.source_path}: OK ({cfg.name})")
    return EXIT_OK

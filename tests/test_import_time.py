"""Start-up: `--help` and `check-config` import neither numpy nor python-can nor matplotlib.

Measured with ``python -X importtime`` in a fresh interpreter (every module
the process imports is listed on stderr), so an import hidden in any module
on the way (a config section importing its driver, say) is caught.
"""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
HEAVY = ("numpy", "can", "matplotlib")


def imported_modules(*args: str) -> set[str]:
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "runtime.cli", *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    names = set()
    for line in proc.stderr.splitlines():
        m = re.match(r"import time:\s+\d+ \|\s+\d+ \|\s*(\S+)$", line)
        if m:
            names.add(m.group(1))
    assert "runtime.app" in names, "no -X importtime output: the check would see nothing"
    return names


def heavy_in(names: set[str]) -> set[str]:
    return {n for n in names if n.split(".")[0] in HEAVY}


def subcommands() -> list[str]:
    """Every subcommand the parser has (so a new one is checked without editing this file)."""
    import argparse

    from runtime.cli import build_parser

    (sub,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return sorted(sub.choices)


@pytest.mark.parametrize("args", [("--help",), ("check-config",), ("check-config", "--json"),
                                  ("check-config", "--config", "configs/emulated-rig.yaml")]
                         + [(name, "--help") for name in subcommands()], ids=" ".join)
def test_start_up_imports_no_numpy_can_or_matplotlib(args):
    names = imported_modules(*args)
    assert not heavy_in(names), f"`arcnn-hil {' '.join(args)}` imports {sorted(heavy_in(names))}"


def test_every_subcommand_is_checked():
    """The list above comes from the parser; it must not come out empty or miss the known ones."""
    assert {"sim", "sweep", "report", "replay", "check-config", "control", "plant", "run", "status",
            "latency-test", "robustness"} <= set(subcommands())


def test_the_check_sees_a_heavy_import():
    """The parser itself: a direct run imports numpy (signals) but not matplotlib or python-can."""
    names = imported_modules("sim", "--direct", "--controller", "pid", "--case", "1", "--duration-s", "0.05")
    assert "numpy" in heavy_in(names)
    assert not {n for n in names if n.split(".")[0] in ("can", "matplotlib")}, \
        "a direct run with no --out needs neither the bus nor figures"


def test_static_interface_list_matches_the_installed_python_can():
    """drivers.busconfig validates names without importing python-can: its copy must stay current."""
    import can.interfaces

    from drivers.busconfig import BUILTIN_INTERFACES, INPROC_INTERFACE, INTERFACES
    from drivers.inproc import INPROC_INTERFACE as REGISTERED

    assert INPROC_INTERFACE == REGISTERED
    assert set(INTERFACES) == set(can.interfaces.VALID_INTERFACES)
    assert BUILTIN_INTERFACES <= set(can.interfaces.VALID_INTERFACES)
    assert "nonesuch" not in INTERFACES and "virtual" in INTERFACES


def test_bus_config_is_the_same_class_from_both_modules():
    from drivers.bus import BusConfig as FromBus
    from drivers.busconfig import BusConfig

    assert FromBus is BusConfig


def test_a_bad_interface_name_is_a_config_error_with_its_key_path(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("bus:\n  interface: socketcann\n")
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "check-config", "--config", str(path)],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 2
    assert "bus.interface: 'socketcann' is not one of" in proc.stderr and "socketcan" in proc.stderr
    assert proc.stderr.count("\n") == 1, proc.stderr

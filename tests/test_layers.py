"""The layers of the architecture, enforced on the imports (an ast walk, imports inside functions count).

Floors (runtime/__init__.py): nothing imports upward, the control maths
import no I/O, only drivers/ imports python-can, the controller daemon does
not load the simulator, the plant emulator or numpy, and there is no cycle.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("runtime", "drivers", "plant_emulator", "arcnn_hil_configs")
STDLIB = set(sys.stdlib_module_names)


def _modules() -> dict[str, Path]:
    mods = {}
    for top in PACKAGES[:3]:
        for path in (ROOT / top).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            mods[name.removesuffix(".__init__")] = path
    return mods


MODULES = _modules()


def imports_of(path: Path, module: str) -> set[str]:
    """Absolute names of everything ``path`` imports (module level or inside functions)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in MODULES)
    return found


def project_deps(module: str) -> set[str]:
    return {n for n in imports_of(MODULES[module], module) if n.split(".")[0] in PACKAGES}


def third_party(module: str) -> set[str]:
    return {n.split(".")[0] for n in imports_of(MODULES[module], module)
            if n.split(".")[0] not in PACKAGES and n.split(".")[0] not in STDLIB and n != "__future__"}


def in_room(name: str, room: str) -> bool:
    return name == room or name.startswith(room + ".")


# Who may import what (project packages); a module matches the longest room it is in.
ALLOWED = {
    "runtime.errors": (),
    "runtime.control": ("runtime.control", "runtime.errors"),
    "drivers": ("drivers", "runtime.errors", "runtime.threads", "arcnn_hil_configs"),
    "runtime.frames": ("drivers", "runtime.errors"),
    "runtime.config": ("runtime.config", "runtime.control", "runtime.errors", "runtime.frames", "drivers",
                       "plant_emulator.config", "arcnn_hil_configs"),
    "plant_emulator": ("plant_emulator", "runtime.frames", "runtime.errors", "drivers", "runtime.control"),
    "runtime.node": ("runtime.node", "runtime.control", "runtime.frames", "runtime.errors", "drivers",
                     "runtime.config.sections"),
    "runtime.record": ("runtime.record", "runtime.errors", "runtime.threads"),
    "runtime.sim": ("runtime.sim", "runtime.node", "runtime.control", "runtime.frames", "runtime.config",
                    "runtime.errors", "runtime.app", "plant_emulator", "drivers", "runtime.record"),
    "runtime.rt": ("runtime.rt", "runtime.node", "runtime.control", "runtime.frames", "runtime.config",
                   "runtime.errors", "runtime.app", "plant_emulator", "drivers", "runtime.record"),
    "runtime.app": ("runtime.config", "runtime.frames", "runtime.errors", "drivers"),
    "runtime.cli": ("runtime",),
    "runtime": (),
}
# Third-party packages a room may import.
THIRD_PARTY = {
    "runtime.control": set(),
    "runtime.errors": set(),
    "runtime.node": set(),
    "runtime.frames": set(),
    "plant_emulator": set(),
    "runtime.rt": set(),
    "runtime.cli": set(),
    "runtime.app": set(),
    "runtime.config": {"yaml"},
    "runtime.record": {"yaml"},
    "runtime.record.reader": {"numpy"},
    "drivers": {"can", "yaml"},
    "runtime.sim": {"numpy", "matplotlib", "distributed"},  # distributed: `sweep --dask` (optional extra)
    "runtime": set(),
}


def room_of(module: str, table: dict) -> str:
    return max((r for r in table if in_room(module, r)), key=len)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_stay_on_their_floor(module):
    room = room_of(module, ALLOWED)
    bad = sorted(d for d in project_deps(module) if not any(in_room(d, ok) for ok in ALLOWED[room]))
    assert not bad, f"{module} ({room}) imports {bad}; allowed: {ALLOWED[room]}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_third_party_imports(module):
    room = room_of(module, THIRD_PARTY)
    bad = sorted(third_party(module) - THIRD_PARTY[room])
    assert not bad, f"{module} ({room}) imports {bad}; allowed: {sorted(THIRD_PARTY[room])}"


def closure(module: str) -> set[str]:
    seen, todo = set(), [module]
    while todo:
        m = todo.pop()
        for d in project_deps(m):
            while d and d not in MODULES:
                d = d.rpartition(".")[0]
            if d and d not in seen:
                seen.add(d)
                todo.append(d)
    return seen


def test_the_controller_daemon_loads_no_simulator_emulator_or_numpy():
    deps = closure("runtime.rt.daemon")
    # plant_emulator.config is plain dataclasses: a rig's config file holds those sections.
    assert not {d for d in deps if in_room(d, "runtime.sim")
                or (in_room(d, "plant_emulator") and d != "plant_emulator.config")}, deps
    assert not set().union(*(third_party(d) for d in deps | {"runtime.rt.daemon"})) & {"numpy", "matplotlib"}


def test_no_import_cycles():
    graph = {}
    for m in MODULES:
        deps = set()
        for d in project_deps(m):
            while d and d not in MODULES:
                d = d.rpartition(".")[0]
            if d and d != m:
                deps.add(d)
        graph[m] = deps
    cycles = [(a, b) for a in graph for b in graph[a] if a < b and a in closure(b) and b in closure(a)]
    assert not cycles, cycles


def test_the_walk_sees_a_forbidden_import(tmp_path):
    """The checker itself: a control module importing python-can is caught."""
    path = tmp_path / "bad.py"
    path.write_text("import math\ndef f():\n    import can\n    from runtime.sim import direct\n")
    names = imports_of(path, "runtime.control.bad")
    assert "can" in names and "runtime.sim" in names


def test_every_package_is_shipped():
    """A non-editable install (the README's first command) ships exactly the packages listed in pyproject."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for top in PACKAGES[:3] for p in (ROOT / top).rglob("__init__.py")}
    assert found <= listed, f"not shipped by `pip install .`: {sorted(found - listed)}"

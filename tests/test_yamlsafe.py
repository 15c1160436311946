"""The hardened configuration reader (runtime/yamlsafe.py) and the corpus of hostile configurations."""
import os
import re
import threading
import tracemalloc
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import pytest
import yaml

from runtime.cli import build_parser, main
from runtime.config import yamlsafe
from runtime.config.schema import ConfigError, build, excerpt, validate_defaults
from runtime.config.yamlsafe import (
    ConfigFileError,
    Limits,
    apply_sets,
    deep_merge,
    parse_text,
    read_config_mapping,
)

from conftest import CONFIGS

CORPUS = Path(__file__).resolve().parent / "hostile_configs"
MAX_LINE = 400


# --------------------------------------------------------------------------------------
# The corpus: tests/hostile_configs/ + expected/*.yaml (format in its README.md)


def _fifo(tmp_path):
    path = tmp_path / "config.fifo"
    os.mkfifo(path)

    # Should the reader ever open it, a writer appears after 20 s so the test
    # fails (it would then read "name: fifo" and exit 0) instead of hanging.
    def unblock():
        try:
            fd = os.open(path, os.O_WRONLY)
            os.write(fd, b"name: fifo\n")
            os.close(fd)
        except OSError:
            pass

    timer = threading.Timer(20.0, unblock)
    timer.daemon = True
    timer.start()
    return path, [], timer.cancel


def _symlink_to_dev_zero(tmp_path):
    link = tmp_path / "zero.yaml"
    link.symlink_to("/dev/zero")
    return link, []


def _sparse(tmp_path):
    path = tmp_path / "huge.yaml"
    with open(path, "wb") as fh:
        fh.truncate(50 << 20)
    return path, []


def _one_byte_over(tmp_path):
    path = tmp_path / "big.yaml"
    head = b"name: big\n"
    path.write_bytes(head + b"#" * ((1 << 20) + 1 - len(head) - 1) + b"\n")
    return path, []


GENERATORS = {
    "fifo": _fifo,
    "dev_zero": lambda tmp_path: (Path("/dev/zero"), []),
    "symlink_to_dev_zero": _symlink_to_dev_zero,
    "directory": lambda tmp_path: (tmp_path, []),
    "missing": lambda tmp_path: (tmp_path / "no-such-config.yaml", []),
    "sparse_50_mib": _sparse,
    "one_byte_over_1_mib": _one_byte_over,
    "set_value_over_64_kib": lambda tmp_path: (CORPUS / "set_target.yaml", ["--set", "name=" + "x" * (70 << 10)]),
}


def _entries():
    entries = []
    for exp in sorted((CORPUS / "expected").glob("*.yaml")):
        for i, entry in enumerate(yaml.safe_load(exp.read_text(encoding="utf-8"))):
            name = entry.get("file") or f"generate:{entry['generate']}"
            args = " ".join(entry.get("args", ()))
            label = f"{exp.stem}:{name}" + (f" {args[:40]}" if args else "")
            entries.append(pytest.param(entry, id=label))
    return entries


ENTRIES = _entries()


def _key_pattern(key: str) -> re.Pattern:
    # The key path on the line: KEY itself, or KEY followed by more components.
    return re.compile(r"(^|\s)" + re.escape(key) + r"([.\[][^\s]*)?: ")


@pytest.fixture(params=[L.__name__ for L in yamlsafe.LOADERS])
def loader(request, monkeypatch):
    """Each parser PyYAML offers here: libyaml's and the pure-Python one (a rig's PyYAML may lack libyaml)."""
    monkeypatch.setattr(yamlsafe, "_Loader", getattr(yamlsafe, request.param))
    return request.param


@pytest.mark.parametrize("entry", ENTRIES)
def test_hostile_config(entry, loader, tmp_path, capsys, monkeypatch):
    cleanup = None
    if "generate" in entry:
        made = GENERATORS[entry["generate"]](tmp_path)
        path, extra = made[0], made[1]
        cleanup = made[2] if len(made) > 2 else None
    else:
        # Run from the corpus directory, as a user runs `--config NAME`: the
        # messages then show the short relative paths the entries expect.
        monkeypatch.chdir(CORPUS)
        path, extra = entry["file"], []
    argv = [entry.get("command", "check-config"), "--config", str(path), *entry.get("args", ()), *extra]
    try:
        rc = main(argv)
    finally:
        if cleanup:
            cleanup()
    err = capsys.readouterr().err
    assert rc == entry["exit"], err
    if entry["exit"] == 0:
        assert err == ""
        return
    lines = err.splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert "Traceback" not in line
    assert len(line) <= MAX_LINE, f"{len(line)} characters"
    assert entry["message"] in line
    if "key" in entry:
        assert _key_pattern(entry["key"]).search(line), f"key path {entry['key']!r} not in {line!r}"
    if "where" in entry:
        assert entry["where"] in line


def test_every_corpus_file_has_an_expectation():
    named = {e.values[0].get("file") for e in ENTRIES}
    files = {p.name for p in CORPUS.iterdir() if p.is_file() and p.name != "README.md"}
    assert files - named == set()
    assert {n for n in named if n} - files == set()
    generated = {e.values[0]["generate"] for e in ENTRIES if "generate" in e.values[0]}
    assert generated <= set(GENERATORS)
    assert len(ENTRIES) >= 25


# --------------------------------------------------------------------------------------
# What the reader accepts is what PyYAML reads


@pytest.mark.parametrize("name", sorted(p.name for p in CONFIGS.glob("*.yaml")))
def test_shipped_configs_read_as_safe_load_reads_them(name, loader):
    path = CONFIGS / name
    assert read_config_mapping(path) == yaml.safe_load(path.read_text(encoding="utf-8"))


def test_utf8_byte_order_mark_is_accepted(tmp_path):
    text = (CONFIGS / "emulated-rig.yaml").read_text(encoding="utf-8")
    path = tmp_path / "bom.yaml"
    path.write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert read_config_mapping(path) == yaml.safe_load(text)


def test_aliases_within_the_budget_expand_as_in_pyyaml():
    text = "grid: &axis [-1.0, 0.0, 1.0]\nnet: {grid: [*axis, *axis]}\n"
    assert parse_text(text, "t") == yaml.safe_load(text)


def test_billion_laughs_is_refused_early_in_little_memory(loader):
    path = CORPUS / "billion_laughs.yaml"
    tracemalloc.start()
    try:
        with pytest.raises(ConfigFileError) as info:
            read_config_mapping(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # Refused at the first level over 2·10^4 values (lol4, line 7 of 13): the
    # rest of the file is never composed.  Measured peak 67 KiB (the read
    # buffer and a few hundred nodes).
    assert ":7:" in str(info.value) and "lol4" in str(info.value)
    assert peak < 134 << 10, peak


@pytest.mark.parametrize("limit", [3, 32])
def test_depth_limit_is_exact(limit):
    def nested(depth):  # the top-level mapping is level 1
        return "a: " + "[" * (depth - 2) + "1" + "]" * (depth - 2)

    parse_text(nested(limit), "t", Limits(max_depth=limit))
    with pytest.raises(ConfigFileError, match=f"nested deeper than {limit} levels"):
        parse_text(nested(limit + 1), "t", Limits(max_depth=limit))


def test_node_limit_counts_expanded_aliases():
    # a: 1 mapping + key + list + 3 items = 6 values; b: key + alias of 4 = 5 more.
    text = "a: &x [1, 2, 3]\nb: *x\n"
    parse_text(text, "t", Limits(max_nodes=11))
    with pytest.raises(ConfigFileError, match="more than 10 values"):
        parse_text(text, "t", Limits(max_nodes=10))


def test_alias_limit_is_exact():
    text = "x: &x 1\ny: [" + ", ".join(["*x"] * 5) + "]\n"
    parse_text(text, "t", Limits(max_aliases=5))
    with pytest.raises(ConfigFileError, match="more than 4 aliases"):
        parse_text(text, "t", Limits(max_aliases=4))


def test_size_limit_is_exact(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_bytes(b"name: x\n" + b"#" * 91 + b"\n")  # 100 bytes
    assert read_config_mapping(path, max_bytes=100) == {"name": "x"}
    with pytest.raises(ConfigFileError, match="101 bytes, over the limit of 100 bytes"):
        path.write_bytes(path.read_bytes() + b"\n")
        read_config_mapping(path, max_bytes=100)


def test_non_regular_files_are_refused_before_any_open(tmp_path, monkeypatch):
    fifo = tmp_path / "f"
    os.mkfifo(fifo)
    opened = []
    real_open = os.open
    monkeypatch.setattr(yamlsafe.os, "open", lambda *a, **k: opened.append(a) or real_open(*a, **k))
    for path in (fifo, Path("/dev/zero"), Path("/dev/null"), tmp_path):
        with pytest.raises(ConfigFileError, match="must be a regular file"):
            read_config_mapping(path)
    assert opened == []


def test_regular_files_are_opened_non_blocking_and_checked_again(tmp_path, monkeypatch):
    good, other = tmp_path / "good.yaml", tmp_path / "other.yaml"
    good.write_text("name: good\n")
    other.write_text("name: other\n")
    flags = []
    real_open = os.open

    def record(path, fl, *a):
        flags.append(fl)
        return real_open(path, fl, *a)

    monkeypatch.setattr(yamlsafe.os, "open", record)
    assert read_config_mapping(good) == {"name": "good"}
    assert flags and flags[0] & os.O_NONBLOCK
    # The file is swapped between stat and open: the descriptor is not the file checked.
    monkeypatch.setattr(yamlsafe.os, "open", lambda path, fl, *a: real_open(other, fl, *a))
    with pytest.raises(ConfigFileError, match="replaced while being opened"):
        read_config_mapping(good)


def test_utf8_error_gives_byte_offset_line_and_column(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_bytes(b"name: ok\nplant:\n  spool_order: n\xffne\n")
    with pytest.raises(ConfigFileError) as info:
        read_config_mapping(path)
    assert str(info.value) == f"{path}:3:17: not UTF-8: byte 0xff at byte offset 32 (invalid start byte)"


def test_duplicate_key_names_both_lines(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("plant:\n  mass_kg: 40\n  area1_m2: 2.0e-4\n  mass_kg: 80\n")
    with pytest.raises(ConfigFileError) as info:
        read_config_mapping(path)
    assert str(info.value) == f"{path}:4:3: plant.mass_kg: duplicate key (first at line 2)"
    assert info.value.key_path == "plant.mass_kg"


# --------------------------------------------------------------------------------------
# extends:


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_deep_merge_mappings_merge_everything_else_replaces():
    base = {"a": {"x": 1, "y": [1, 2], "deep": {"k": 1}}, "s": 1, "n": 3}
    over = {"a": {"y": [3], "z": 2, "deep": {"j": 2}}, "s": None}
    assert deep_merge(base, over) == {"a": {"x": 1, "y": [3], "z": 2, "deep": {"k": 1, "j": 2}}, "s": None, "n": 3}
    assert base == {"a": {"x": 1, "y": [1, 2], "deep": {"k": 1}}, "s": 1, "n": 3}


def test_extends_paths_are_relative_to_the_file_that_names_them(tmp_path):
    _write(tmp_path / "common" / "plant.yaml", "plant: {mass_kg: 40.0, area1_m2: 2.0e-4}\nname: plant\n")
    _write(tmp_path / "base.yaml", "extends: common/plant.yaml\nname: base\nloop: {period_s: 1.0e-3}\n")
    child = _write(tmp_path / "studies" / "heavy.yaml", "extends: ../base.yaml\nplant: {mass_kg: 60.0}\n")
    assert read_config_mapping(child) == {
        "name": "base", "loop": {"period_s": 1e-3}, "plant": {"mass_kg": 60.0, "area1_m2": 2e-4}}


def test_extends_list_merges_left_to_right_then_the_file(tmp_path):
    _write(tmp_path / "a.yaml", "name: a\nplant: {mass_kg: 1, area1_m2: 1}\n")
    _write(tmp_path / "b.yaml", "name: b\nplant: {mass_kg: 2}\n")
    top = _write(tmp_path / "top.yaml", "extends: [a.yaml, b.yaml]\nplant: {area1_m2: 3}\n")
    assert read_config_mapping(top) == {"name": "b", "plant": {"mass_kg": 2, "area1_m2": 3}}


def test_extends_diamond_is_not_a_cycle(tmp_path):
    _write(tmp_path / "d.yaml", "name: d\n")
    _write(tmp_path / "b.yaml", "extends: d.yaml\nb: 1\n")
    _write(tmp_path / "c.yaml", "extends: d.yaml\nc: 1\n")
    top = _write(tmp_path / "a.yaml", "extends: [b.yaml, c.yaml]\n")
    assert read_config_mapping(top) == {"name": "d", "b": 1, "c": 1}


def test_extends_depth_limit_is_exact(tmp_path):
    for i in range(4):
        _write(tmp_path / f"{i}.yaml", f"extends: {i + 1}.yaml\n" if i < 3 else "name: last\n")
    assert read_config_mapping(tmp_path / "0.yaml", max_extends=3) == {"name": "last"}
    with pytest.raises(ConfigFileError, match="more than 2 levels of extends"):
        read_config_mapping(tmp_path / "0.yaml", max_extends=2)


def test_extends_cycle_through_a_symlink_is_found(tmp_path):
    _write(tmp_path / "a.yaml", "extends: link.yaml\n")
    (tmp_path / "link.yaml").symlink_to(tmp_path / "a.yaml")
    with pytest.raises(ConfigFileError, match="cycle"):
        read_config_mapping(tmp_path / "a.yaml")


def test_merged_files_together_are_held_to_the_node_limit(tmp_path):
    _write(tmp_path / "a.yaml", "a: [1, 2, 3, 4, 5, 6]\n")
    _write(tmp_path / "b.yaml", "b: [1, 2, 3, 4, 5, 6]\n")
    top = _write(tmp_path / "top.yaml", "extends: [a.yaml, b.yaml]\n")
    assert read_config_mapping(top, max_nodes=20)
    with pytest.raises(ConfigFileError, match="merged configuration has more than 15 values"):
        read_config_mapping(top, max_nodes=15)


# --------------------------------------------------------------------------------------
# --set


def test_set_values_are_yaml_typed():
    out = apply_sets({}, ["plant.mass_kg=60", "plant.area1_m2=2.5e-4", "a.list=[0, 1]", "a.flag=true",
                          "a.text=hello world", "a.none=", "a.map={k: 1}"])
    assert out == {"plant": {"mass_kg": 60, "area1_m2": 2.5e-4},
                   "a": {"list": [0, 1], "flag": True, "text": "hello world", "none": None, "map": {"k": 1}}}
    assert type(out["plant"]["mass_kg"]) is int


def test_set_applies_in_order_and_changes_nothing_shared():
    data = parse_text("x: &shared {k: 1}\ny: *shared\nsection:\n", "t")
    out = apply_sets(data, ["x.k=2", "x.k=3", "section.key=4"])
    assert out["x"] == {"k": 3} and out["y"] == {"k": 1} and out["section"] == {"key": 4}
    assert data == {"x": {"k": 1}, "y": {"k": 1}, "section": None}


@pytest.mark.parametrize("item, words", [
    ("plant.mass_kg", "missing '='"),
    ("=1", "empty key"),
    ("a..b=1", "empty or padded component"),
    ("a.=1", "empty or padded component"),
    ("a. b=1", "empty or padded component"),
    ("x.y=1", "cannot set inside x: it is an integer"),
    ("extends=a.yaml", "cannot be set"),
    ("a=[1", "--set 'a':"),
])
def test_bad_set_items_are_refused_in_one_line(item, words):
    with pytest.raises(ConfigFileError) as info:
        apply_sets({"x": 5}, [item])
    assert words in str(info.value)
    assert "\n" not in str(info.value)


def test_set_key_path_goes_into_value_errors():
    with pytest.raises(ConfigFileError) as info:
        apply_sets({}, ["controllers.arcnn={k1: 1, k1: 2}"])
    assert info.value.key_path == "controllers.arcnn.k1"


def test_every_subcommand_with_config_takes_set():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    with_config = {name: p for name, p in sub.choices.items()
                   if any("--config" in a.option_strings for a in p._actions)}
    assert {"sim", "check-config", "control", "plant", "run"} <= set(with_config)
    for name, p in with_config.items():
        assert any("--set" in a.option_strings for a in p._actions), name


@pytest.mark.parametrize("command", ["sim", "check-config", "control", "plant", "run"])
def test_set_reaches_the_loader_of_every_subcommand(command, capsys):
    rc = main([command, "--config", str(CONFIGS / "emulated-rig.yaml"), "--set", "loop.period_s=5"])
    err = capsys.readouterr().err.splitlines()
    assert rc == 2
    assert len(err) == 1 and "loop.period_s: 5.0 is out of range" in err[0]


# --------------------------------------------------------------------------------------
# runtime.config.schema: excerpts, max_items, sorted_unique, nesting


def _shared_tree(levels=9, width=10):
    x = [0] * width
    for _ in range(levels):
        x = [x] * width  # 10^10 leaves, 100 list objects
    return x


def test_excerpt_of_a_shared_tree_is_short():
    text = excerpt(_shared_tree())
    assert text.startswith("[[[") and len(text) <= 60


@dataclass(frozen=True)
class _Net:
    name: str = "net"
    grid: tuple[tuple[float, ...], ...] = field(default=(), metadata={"sorted_unique": True, "max_items": 4})
    gains: tuple[float, ...] = field(default=(), metadata={"sorted_unique": True, "range": (0.0, 10.0)})
    table: dict = field(default_factory=dict, metadata={"max_items": 2})
    x: float = 0.0


def test_schema_messages_quote_a_short_excerpt():
    with pytest.raises(ConfigError) as info:
        build(_Net, {"name": _shared_tree()})
    assert len(str(info.value)) < 120
    with pytest.raises(ConfigError) as info:
        build(_Net, {"x": "y" * 100_000})
    assert len(str(info.value)) < 120


def test_schema_refuses_a_huge_int_for_a_float_without_overflow():
    with pytest.raises(ConfigError, match="not finite") as info:
        build(_Net, {"x": 10 ** 400})
    assert len(str(info.value)) < 120


class _Unconvertible(list):
    def __iter__(self):
        raise AssertionError("items were converted before the count was checked")


def test_max_items_is_checked_before_any_item_is_converted():
    with pytest.raises(ConfigError) as info:
        build(_Net, {"grid": _Unconvertible([[0.0]] * 5)})
    assert info.value.key_path == "grid" and "5 items; allowed at most 4" in info.value.message
    with pytest.raises(ConfigError, match="3 entries; allowed at most 2"):
        build(_Net, {"table": {"a": 1, "b": 2, "c": 3}})
    with pytest.raises(ConfigError) as info:
        build(_Net, {"grid": [[0.0, 1.0, 2.0, 3.0, 4.0]]})  # inner levels too
    assert info.value.key_path == "grid[0]"


@pytest.mark.parametrize("grid, key_path, words", [
    ([[0.0, 1.0, 1.0]], "grid[0][2]", "repeats"),
    ([[0.0, 1.0], [-1.0, 2.0, 1.5]], "grid[1][2]", "is below"),
])
def test_sorted_unique_names_the_item(grid, key_path, words):
    with pytest.raises(ConfigError) as info:
        build(_Net, {"grid": grid})
    assert info.value.key_path == key_path and words in info.value.message


def test_sorted_unique_checks_each_axis_not_the_list_of_axes():
    assert build(_Net, {"grid": [[5.0, 6.0], [0.0, 1.0]], "gains": [0, 1, 2.5]}).grid == ((5.0, 6.0), (0.0, 1.0))
    with pytest.raises(ConfigError, match="sorted and unique"):
        build(_Net, {"gains": [2.0, 1.0]})


def test_validate_defaults_checks_sequence_metadata():
    @dataclass(frozen=True)
    class Bad:
        axis: tuple[float, ...] = field(default=(0.0, 0.0), metadata={"sorted_unique": True})

    with pytest.raises(ConfigError, match="axis"):
        validate_defaults(Bad)


@dataclass(frozen=True)
class _Chain:
    next: Optional["_Chain"] = None


def test_schema_nesting_is_bounded_whatever_the_types():
    data: dict = {}
    for _ in range(200):
        data = {"next": data}
    with pytest.raises(ConfigError, match="nested deeper than 64 levels"):
        build(_Chain, data)


def test_config_error_text_is_one_short_line():
    err = ConfigError("a.b", "first line\nsecond line " + "x" * 1000)
    assert "\n" not in str(err) and len(str(err)) < 260


def test_reader_module_depends_only_on_the_config_error():
    source = Path(yamlsafe.__file__).read_text()
    imports = set(re.findall(r"^\s*(?:from|import) (\S+)", source, re.M))
    project = {m for m in imports if m.split(".")[0] in ("runtime", "drivers", "plant_emulator")}
    assert project == {"runtime.errors"}
    assert "from runtime.errors import ConfigError\n" in source


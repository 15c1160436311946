"""Typed configuration: YAML mappings into frozen dataclasses, validated once.

Every configuration section in the project is a frozen dataclass whose fields
carry their allowed range in ``field(metadata=...)``.  The convention needs no
import, so ``drivers/`` and ``plant_emulator/`` can declare their sections
without depending on ``runtime/``::

    period_s: float = field(default=1e-3, metadata={"range": (1e-5, 0.1)})
    mode: str = field(default="sync", metadata={"choices": ("sync", "free")})

``range`` is inclusive ``(lo, hi)``; either end may be ``None``.  ``range_open``
gives an exclusive ``(lo, hi)`` instead.  For sequences (``tuple[float, ...]``,
also nested, such as a grid ``tuple[tuple[float, ...], ...]``) the metadata
applies to every level and the ranges to every item:

* ``max_items``: at most this many items, checked before any item is
  converted (a 10⁶-item grid is refused, not built); also for ``dict`` fields;
* ``sorted_unique: True``: every sequence of numbers in the field (for a grid,
  each axis) must be strictly increasing;
* ``length``: exactly this many items (an int or a tuple of allowed counts).

Cross-field rules go in the dataclass's ``__post_init__`` raising
:class:`ConfigError` with the key path of the offending field (use
:func:`fail`).

:func:`build` turns a mapping into such a dataclass: unknown keys are refused
with a did-you-mean, every value is type-checked and range-checked, and the
error message names the key path (``plant.supply_pressure_pa``) and the allowed
range.  It is the only place that interprets configuration data.  Messages
quote values through :func:`excerpt` (at most :data:`EXCERPT_CHARS`
characters, computed without walking a whole structure), and the recursion is
refused beyond :data:`MAX_NESTING` levels whatever the data or the types.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import reprlib
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from runtime.errors import ConfigError, fail  # noqa: F401 - re-exported

T = TypeVar("T")

EXCERPT_CHARS = 60
MAX_NESTING = 64

_repr = reprlib.Repr()
_repr.maxlevel, _repr.maxlist, _repr.maxtuple, _repr.maxdict = 3, 6, 6, 4
_repr.maxset = _repr.maxfrozenset = _repr.maxdeque = _repr.maxarray = 6
_repr.maxstring = _repr.maxother = _repr.maxlong = EXCERPT_CHARS


def excerpt(value: Any, limit: int = EXCERPT_CHARS) -> str:
    """A short ``repr`` of ``value``: bounded work and at most ``limit`` characters.

    A value read through YAML aliases may share subtrees a billion times over;
    ``repr()`` of it would never end, so only a few items of a few levels are
    looked at.
    """
    try:
        text = _repr.repr(value)
    except Exception:  # a repr that fails must not turn a config error into a traceback
        text = f"<{type(value).__name__}>"
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _short_key(key: Any) -> str:
    """A key as it goes into a key path: plain if it is a plain word, else a short repr."""
    if isinstance(key, str) and key.isprintable() and " " not in key:
        return key if len(key) <= 40 else key[:39] + "…"
    return excerpt(key, 40)


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _describe_range(meta: Mapping[str, Any]) -> str:
    if "range" in meta:
        lo, hi = meta["range"]
        return f"[{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"
    lo, hi = meta["range_open"]
    return f"({'-inf' if lo is None else lo}, {'inf' if hi is None else hi})"


def _check_range(value: float, meta: Mapping[str, Any], path: str) -> None:
    if "range" in meta:
        lo, hi = meta["range"]
        ok = (lo is None or value >= lo) and (hi is None or value <= hi)
    elif "range_open" in meta:
        lo, hi = meta["range_open"]
        ok = (lo is None or value > lo) and (hi is None or value < hi)
    else:
        return
    if not ok:
        fail(path, f"{excerpt(value)} is out of range; allowed {_describe_range(meta)}")


def _convert(value: Any, tp: Any, path: str, meta: Mapping[str, Any], depth: int = 0) -> Any:
    if depth > MAX_NESTING:
        fail(path, f"nested deeper than {MAX_NESTING} levels")
    depth += 1
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        if len(non_none) == 1:
            return _convert(value, non_none[0], path, meta, depth)
        for arg in non_none:
            try:
                return _convert(value, arg, path, meta, depth)
            except ConfigError:
                continue
        fail(path, f"{excerpt(value)} matches none of {tp}")
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            fail(path, f"{excerpt(value)} is not one of {list(allowed)}")
        return value
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            fail(path, f"expected a mapping, got {type(value).__name__}")
        return build(tp, value, path, _depth=depth)
    if origin in (tuple, list):
        args = typing.get_args(tp)
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
            fail(path, f"expected a list, got {type(value).__name__}")
        # Counts first: nothing is converted (or allocated) for a list that is too long.
        if "max_items" in meta and len(value) > meta["max_items"]:
            fail(path, f"{len(value)} items; allowed at most {meta['max_items']}")
        if "length" in meta and len(value) not in _as_tuple(meta["length"]):
            fail(path, f"expected {meta['length']} items, got {len(value)}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                fail(path, f"expected {len(args)} items, got {len(value)}")
            items = [_convert(v, a, f"{path}[{i}]", meta, depth) for i, (v, a) in enumerate(zip(value, args))]
        else:
            elem = args[0] if args else Any
            items = [_convert(v, elem, f"{path}[{i}]", meta, depth) for i, v in enumerate(value)]
        if meta.get("sorted_unique"):
            _check_sorted_unique(items, path)
        return tuple(items)
    if origin is dict or tp is dict:
        if not isinstance(value, Mapping):
            fail(path, f"expected a mapping, got {type(value).__name__}")
        if "max_items" in meta and len(value) > meta["max_items"]:
            fail(path, f"{len(value)} entries; allowed at most {meta['max_items']}")
        return dict(value)
    if tp is bool:
        if not isinstance(value, bool):
            fail(path, f"expected true or false, got {excerpt(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            # YAML writes 0x080 as an int already; accept "0x80" strings too.
            if isinstance(value, str):
                try:
                    value = int(value, 0)
                except ValueError:
                    fail(path, f"expected an integer, got {excerpt(value)}")
            else:
                fail(path, f"expected an integer, got {excerpt(value)}")
        _check_range(value, meta, path)
        return value
    if tp is float:
        if isinstance(value, str):
            # PyYAML reads "1e-3" (no dot) as a string; engineers write it anyway.
            try:
                value = float(value)
            except ValueError:
                fail(path, f"expected a number, got {excerpt(value)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail(path, f"expected a number, got {excerpt(value)}")
        try:
            value = float(value)
        except OverflowError:  # an int of 400 digits
            fail(path, f"{excerpt(value)} is not finite")
        if not math.isfinite(value):
            fail(path, f"{value!r} is not finite")
        _check_range(value, meta, path)
        return value
    if tp is str:
        if not isinstance(value, str):
            fail(path, f"expected a string, got {excerpt(value)}")
        if "choices" in meta and value not in meta["choices"]:
            fail(path, f"{excerpt(value)} is not one of {list(meta['choices'])}")
        return value
    return value


def _check_sorted_unique(items: list, path: str) -> None:
    """Strictly increasing, for a sequence of numbers (a sequence of sequences is checked per item)."""
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in items):
        return
    for i in range(1, len(items)):
        if not items[i] > items[i - 1]:
            what = "repeats" if items[i] == items[i - 1] else "is below"
            fail(f"{path}[{i}]", f"{excerpt(items[i])} {what} the item before it ({excerpt(items[i - 1])}); "
                 "the list must be sorted and unique (strictly increasing)")


def _as_tuple(x: Any) -> tuple:
    return tuple(x) if isinstance(x, (tuple, list)) else (x,)


def build(cls: type[T], data: Mapping[str, Any] | None, path: str = "", *, _depth: int = 0) -> T:
    """Build dataclass ``cls`` from ``data``, validating every key; see module doc."""
    data = {} if data is None else data
    if not isinstance(data, Mapping):
        fail(path, f"expected a mapping, got {type(data).__name__}")
    if _depth > MAX_NESTING:
        fail(path, f"nested deeper than {MAX_NESTING} levels")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if key not in fields:
            short = _short_key(key)
            close = difflib.get_close_matches(short, list(fields), n=1)
            known = sorted(fields)
            more = f" and {len(known) - 10} more" if len(known) > 12 else ""
            hint = f"; did you mean {close[0]!r}?" if close else f"; known keys: {', '.join(known[:10] if more else known)}{more}"
            fail(_join(path, short), f"unknown key{hint}")
    kwargs = {}
    for name, f in fields.items():
        key_path = _join(path, name)
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], key_path, f.metadata, _depth)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            fail(key_path, "is required")
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        # __post_init__ names its field relative to its own section.
        raise ConfigError(_join(path, exc.key_path), exc.message) from None
    except ValueError as exc:
        # Sections of drivers/ and plant_emulator/ raise their own ValueError
        # subclasses carrying ``key_path`` (they must not import runtime/).
        if hasattr(exc, "key_path"):
            raise ConfigError(_join(path, exc.key_path), getattr(exc, "message", str(exc))) from None
        raise ConfigError(path, str(exc)) from None


def validate_defaults(cls: type) -> None:
    """Check that a dataclass's defaults satisfy its own declared ranges (used by tests)."""
    inst = cls()
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        value = getattr(inst, f.name)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            _check_range(value, f.metadata, f.name)
        elif isinstance(value, tuple):  # items' ranges, max_items, sorted_unique
            _convert(value, hints[f.name], f.name, f.metadata)


def to_dict(obj: Any) -> Any:
    """A dataclass tree as plain data (for run records and JSON)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [to_dict(v) for v in obj]
    return obj

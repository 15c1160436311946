"""Typed configuration: YAML mappings into frozen dataclasses, validated once.

Every configuration section in the project is a frozen dataclass whose fields
carry their allowed range in ``field(metadata=...)``.  The convention needs no
import, so ``drivers/`` and ``plant_emulator/`` can declare their sections
without depending on ``runtime/``::

    period_s: float = field(default=1e-3, metadata={"range": (1e-5, 0.1)})
    mode: str = field(default="sync", metadata={"choices": ("sync", "free")})

``range`` is inclusive ``(lo, hi)``; either end may be ``None``.  ``range_open``
gives an exclusive ``(lo, hi)`` instead.  Cross-field rules go in the
dataclass's ``__post_init__`` raising :class:`ConfigError` with the key path
of the offending field (use :func:`fail`).

:func:`build` turns a mapping into such a dataclass: unknown keys are refused
with a did-you-mean, every value is type-checked and range-checked, and the
error message names the key path (``plant.supply_pressure_pa``) and the allowed
range.  It is the only place that interprets configuration data.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from runtime.errors import ConfigError, fail  # noqa: F401 - re-exported

T = TypeVar("T")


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
        fail(path, f"{value!r} is out of range; allowed {_describe_range(meta)}")


def _convert(value: Any, tp: Any, path: str, meta: Mapping[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        if len(non_none) == 1:
            return _convert(value, non_none[0], path, meta)
        for arg in non_none:
            try:
                return _convert(value, arg, path, meta)
            except ConfigError:
                continue
        fail(path, f"{value!r} matches none of {tp}")
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            fail(path, f"{value!r} is not one of {list(allowed)}")
        return value
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            fail(path, f"expected a mapping, got {type(value).__name__}")
        return build(tp, value, path)
    if origin in (tuple, list):
        args = typing.get_args(tp)
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
            fail(path, f"expected a list, got {type(value).__name__}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                fail(path, f"expected {len(args)} items, got {len(value)}")
            items = [_convert(v, a, f"{path}[{i}]", meta) for i, (v, a) in enumerate(zip(value, args))]
        else:
            elem = args[0] if args else Any
            items = [_convert(v, elem, f"{path}[{i}]", meta) for i, v in enumerate(value)]
        if "length" in meta and len(items) not in _as_tuple(meta["length"]):
            fail(path, f"expected {meta['length']} items, got {len(items)}")
        return tuple(items)
    if origin is dict or tp is dict:
        if not isinstance(value, Mapping):
            fail(path, f"expected a mapping, got {type(value).__name__}")
        return dict(value)
    if tp is bool:
        if not isinstance(value, bool):
            fail(path, f"expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            # YAML writes 0x080 as an int already; accept "0x80" strings too.
            if isinstance(value, str):
                try:
                    value = int(value, 0)
                except ValueError:
                    fail(path, f"expected an integer, got {value!r}")
            else:
                fail(path, f"expected an integer, got {value!r}")
        _check_range(value, meta, path)
        return value
    if tp is float:
        if isinstance(value, str):
            # PyYAML reads "1e-3" (no dot) as a string; engineers write it anyway.
            try:
                value = float(value)
            except ValueError:
                fail(path, f"expected a number, got {value!r}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail(path, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            fail(path, f"{value!r} is not finite")
        _check_range(value, meta, path)
        return value
    if tp is str:
        if not isinstance(value, str):
            fail(path, f"expected a string, got {value!r}")
        if "choices" in meta and value not in meta["choices"]:
            fail(path, f"{value!r} is not one of {list(meta['choices'])}")
        return value
    return value


def _as_tuple(x: Any) -> tuple:
    return tuple(x) if isinstance(x, (tuple, list)) else (x,)


def build(cls: type[T], data: Mapping[str, Any] | None, path: str = "") -> T:
    """Build dataclass ``cls`` from ``data``, validating every key; see module doc."""
    data = {} if data is None else data
    if not isinstance(data, Mapping):
        fail(path, f"expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if key not in fields:
            close = difflib.get_close_matches(str(key), list(fields), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; known keys: {sorted(fields)}"
            fail(_join(path, str(key)), f"unknown key{hint}")
    kwargs = {}
    for name, f in fields.items():
        key_path = _join(path, name)
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], key_path, f.metadata)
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
    for f in dataclasses.fields(cls):
        value = getattr(inst, f.name)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            _check_range(value, f.metadata, f.name)


def to_dict(obj: Any) -> Any:
    """A dataclass tree as plain data (for run records and JSON)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [to_dict(v) for v in obj]
    return obj

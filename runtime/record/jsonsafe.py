"""Valid JSON out of every writer: a non-finite float is ``null`` (standard library only).

JSON has no NaN or Infinity; ``json.dump`` writes them as the tokens ``NaN`` /
``Infinity`` / ``-Infinity`` by default, which ``jq``, browsers and most JSON
libraries refuse.  Every JSON this program writes (``sim --json``, a record's
``summary.json``, ``report``, ``replay``, ``robustness``, the daemons'
summaries, ``status`` snapshots, the sweep's files) goes through
:func:`json_safe` and is written with ``allow_nan=False``, so a value that
slips past it raises instead of writing bad JSON.

Keys are kept as they are; only values change.  Where a reader needs to tell
NaN from ±inf the writer says so in a key of its own (``diverged``,
``runaway``, ``replay``'s ``nonfinite`` keys).  Readers accept both: old files
with the tokens (``json.loads`` reads them) and new ones with ``null``.

Floor 2 (runtime/record): the daemons import it without numpy.
"""
from __future__ import annotations

import json
import math
import numbers
from typing import Any, TextIO

__all__ = ["json_safe", "dumps", "dump", "nonfinite_text"]


def json_safe(x: Any) -> Any:
    """``x`` with every non-finite float (numpy's too) as None, dicts, lists and tuples walked; keys unchanged."""
    if isinstance(x, float):  # float and its subclasses (numpy.float64)
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if x is None or isinstance(x, (str, int)):
        return x
    # Other real numbers (numpy.float32, ...): a non-finite one is None, a finite one is left to
    # the writer's ``default``.
    return None if nonfinite_text(x) is not None else x


def nonfinite_text(x: Any) -> str | None:
    """``"nan"``, ``"inf"`` or ``"-inf"`` for a non-finite float, None otherwise (what a ``null`` stood for)."""
    if isinstance(x, numbers.Real) and not isinstance(x, numbers.Integral):
        try:
            f = float(x)
        except (TypeError, ValueError, OverflowError):
            return None
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
    return None


def _kw(kw: dict) -> dict:
    default = kw.get("default")
    if default is not None:  # what ``default`` makes of an object is made safe too
        kw = dict(kw, default=lambda o: json_safe(default(o)))
    return kw


def dumps(obj: Any, **kw: Any) -> str:
    """``json.dumps`` of :func:`json_safe` (``obj``) with ``allow_nan=False``."""
    return json.dumps(json_safe(obj), allow_nan=False, **_kw(kw))


def dump(obj: Any, fp: TextIO, **kw: Any) -> None:
    """``json.dump`` of :func:`json_safe` (``obj``) with ``allow_nan=False``."""
    json.dump(json_safe(obj), fp, allow_nan=False, **_kw(kw))

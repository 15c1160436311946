"""Compiled generated source, cached: codecs, E2E checks and ports are built for every lockstep run.

The loop-path functions of :mod:`drivers.layout`, :mod:`drivers.e2e` and
:mod:`runtime.frames` are generated Python source, compiled when a layout or
a node is built.  A lockstep run builds both nodes and their layout afresh
(the 12-run table does it 12 times, a sweep hundreds of times), and
``compile()`` was a third of that set-up.  The source fully determines the
code object (the constants are in the source; every binding comes from the
namespace it is executed in), so one code object per source text is reused:
each ``exec`` still makes new function objects in a fresh namespace.
"""
from __future__ import annotations

import functools
from typing import Any

__all__ = ["run_source"]


@functools.lru_cache(maxsize=1024)
def _code(source: str, filename: str):
    return compile(source, filename, "exec")


def run_source(source: str, filename: str, namespace: dict[str, Any]) -> dict[str, Any]:
    """``exec(compile(source, filename, "exec"), namespace)``, the compile done once per text."""
    exec(_code(source, filename), namespace)  # noqa: S102 - the project's own generated source
    return namespace

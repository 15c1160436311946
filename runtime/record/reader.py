"""Reading signal logs (``signals.npy.xz``, written by :mod:`runtime.record.signals`) with numpy.

Kept apart from the writer so that the real-time daemon, which writes but
never reads, does not load numpy (tests/test_layers.py checks it).
"""
from __future__ import annotations

import io
import lzma
import os
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from runtime.record.signals import XZ_MAGIC

__all__ = ["SignalLog", "read_records", "read_signals"]


class SignalLog(NamedTuple):
    records: Any  # numpy structured array, one field per column
    header_rows: int  # rows the NPY header counts (what np.load(lzma.open(...)) returns)
    torn_bytes: int  # bytes after the last complete stream (killed writer, corruption): not read


def read_records(path: str | os.PathLike) -> SignalLog:
    """Every complete row of a signal log, also past the header's count and before a torn end."""
    raw = Path(path).read_bytes()
    if not raw.startswith(XZ_MAGIC):
        raise ValueError(f"{path}: not a signal log (no xz stream)")
    dec = lzma.LZMADecompressor(format=lzma.FORMAT_XZ)
    head = dec.decompress(raw)
    if not dec.eof:
        raise ValueError(f"{path}: NPY header stream is incomplete")
    fh = io.BytesIO(head)
    version = np.lib.format.read_magic(fh)
    if version != (1, 0):
        raise ValueError(f"{path}: NPY version {version}, expected (1, 0)")
    shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
    rest = dec.unused_data
    chunks = []
    torn = 0
    while rest:
        stripped = rest.lstrip(b"\x00")  # xz stream padding
        if not stripped:
            break
        dec = lzma.LZMADecompressor(format=lzma.FORMAT_XZ)
        try:
            out = dec.decompress(stripped)
        except lzma.LZMAError:
            torn = len(stripped)
            break
        if not dec.eof:
            torn = len(stripped)
            break
        chunks.append(out)
        rest = dec.unused_data
    body = b"".join(chunks)
    n = len(body) // dtype.itemsize
    records = np.frombuffer(body, dtype=dtype, count=n).copy()
    return SignalLog(records, int(shape[0]) if shape else 0, torn)


def read_signals(path: str | os.PathLike):
    """``(columns, array)``: the column names and an ``(n_rows, n_columns)`` float64 array."""
    log = read_records(path)
    rec = log.records
    names = rec.dtype.names
    out = np.empty((len(rec), len(names)), dtype=np.float64)
    for j, name in enumerate(names):
        out[:, j] = rec[name]
    return names, out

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

from runtime.record.signals import DTYPES, XZ_MAGIC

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
    # Stream 0 carries no checksum (its row count is rewritten in place): a damaged header
    # is caught by what it must be, the writer's layout, not trusted.
    try:
        version = np.lib.format.read_magic(fh)
        if version != (1, 0):
            raise ValueError(f"NPY version {version}, expected (1, 0)")
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
    except Exception as exc:  # noqa: BLE001 - numpy raises ValueError, tokenize.TokenError, SyntaxError...
        raise ValueError(f"{path}: damaged NPY header ({type(exc).__name__}: {' '.join(str(exc).split())[:120]})") from exc
    _check_layout(path, shape, fortran, dtype)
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
        if len(out) % dtype.itemsize:
            # The writer puts whole rows in every stream: the header's row size is not the writer's.
            raise ValueError(f"{path}: damaged NPY header: stream {len(chunks) + 1} holds {len(out)} bytes, not "
                             f"whole rows of the header's {dtype.itemsize} bytes")
        chunks.append(out)
        rest = dec.unused_data
    body = b"".join(chunks)
    n = len(body) // dtype.itemsize
    records = np.frombuffer(body, dtype=dtype, count=n).copy()
    return SignalLog(records, int(shape[0]) if shape else 0, torn)


def _check_layout(path, shape, fortran, dtype) -> None:
    """The header must describe what :class:`~runtime.record.signals.SignalWriter` writes."""
    allowed = {descr for _, descr in DTYPES.values()}
    bad = None
    if fortran or len(shape) != 1 or dtype.names is None:
        bad = f"shape {shape}, fortran_order {fortran}, descr {dtype.str}"
    else:
        for name in dtype.names:
            ft = dtype.fields[name][0]
            if not (ft.str in allowed or (ft.kind == "V" and name.startswith("f") and name[1:].isdigit())):
                bad = f"column {name!r} of type {ft.str}, not one of {sorted(allowed)}"
                break
    if bad:
        raise ValueError(f"{path}: damaged NPY header: {bad} is not a signal log's")


def read_signals(path: str | os.PathLike):
    """``(columns, array)``: the column names and an ``(n_rows, n_columns)`` float64 array."""
    log = read_records(path)
    rec = log.records
    names = rec.dtype.names
    out = np.empty((len(rec), len(names)), dtype=np.float64)
    for j, name in enumerate(names):
        out[:, j] = rec[name]
    return names, out

"""Helpers of the fuse tests: floats and code objects compared by their bits, a rewrite with nothing cached."""
import struct
import types

from runtime.control import fuse as fuse_module
from runtime.control.fuse import fuse


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


def code_key(code: types.CodeType) -> tuple:
    """What a code object computes with: its bytecode, names and constants (floats by their bits)."""
    consts = tuple(("f", bits(c)) if type(c) is float else ("c", repr(c)) for c in code.co_consts)
    return code.co_code, code.co_names, code.co_varnames, consts


def rewritten_alone(method, instance, **kw):
    """What fuse makes of ``instance`` with nothing cached."""
    saved = fuse_module._FUSED
    fuse_module._FUSED = {}
    try:
        return fuse(method, instance, **kw)
    finally:
        fuse_module._FUSED = saved

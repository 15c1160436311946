"""The worst-case bus load of a frame schedule (standard library only: no python-can).

The formula is in :mod:`drivers.bus`'s docstring (Davis et al. 2007, classic
CAN, 11-bit IDs); :mod:`drivers.bus` re-exports these names.  Kept apart so
that ``arcnn-hil check-config`` checks the load without importing python-can.
"""
from __future__ import annotations

from collections.abc import Mapping

from drivers import BusLoadError, LayoutError

__all__ = ["frame_bits", "bus_load_pct", "check_bus_load"]


def frame_bits(dlc: int) -> int:
    """Worst-case length in bits of a classic CAN 11-bit data frame, interframe space included."""
    if not 0 <= dlc <= 8:
        raise LayoutError(f"classic CAN DLC {dlc} is not in 0..8")
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


def bus_load_pct(layout, bitrate: int, frames_per_s: Mapping[str, float] | None = None) -> float:
    """Worst-case bus load in percent of ``bitrate`` for the given frame rates.

    ``frames_per_s`` maps logical frame names to rates (default: every frame
    of ``layout`` at its nominal period).  See the module docstring for the
    formula.
    """
    if bitrate <= 0:
        raise ValueError("bitrate must be > 0")
    rates = layout.nominal_rates() if frames_per_s is None else frames_per_s
    bits = 0.0
    for name, rate in rates.items():
        if name not in layout:
            raise LayoutError(f"bus load: unknown frame {name!r}; known: {list(layout.frames)}")
        if rate < 0:
            raise ValueError(f"bus load: negative rate for {name!r}")
        bits += frame_bits(layout[name].dlc) * rate
    return 100.0 * bits / bitrate


def check_bus_load(layout, cfg, frames_per_s: Mapping[str, float] | None = None) -> float:
    """:func:`bus_load_pct` at ``cfg.bitrate``; raise :class:`BusLoadError` above ``cfg.bus_load_limit_pct``.

    Returns the figure for the start-up report.
    """
    if cfg.fd:
        raise BusLoadError("bus load of CAN FD is not modelled; use classic CAN", float("nan"), cfg.bus_load_limit_pct)
    rates = layout.nominal_rates() if frames_per_s is None else frames_per_s
    load = bus_load_pct(layout, cfg.bitrate, rates)
    if load > cfg.bus_load_limit_pct:
        parts = ", ".join(
            f"{n} {frame_bits(layout[n].dlc)} bit x {r:g}/s" for n, r in rates.items() if r
        )
        raise BusLoadError(
            f"worst-case bus load {load:.1f}% at {cfg.bitrate} bit/s exceeds "
            f"bus_load_limit_pct {cfg.bus_load_limit_pct:g}% ({parts})",
            load, cfg.bus_load_limit_pct,
        )
    return load

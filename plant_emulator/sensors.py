"""Sensor models of the emulated rig: quantisation, noise, range and latency.

Pure math with an injected random generator: the emulator node and the
lockstep simulation sample the same objects.  ``latency_samples`` delays every
channel by whole samples, as a sensor with a fixed conversion pipeline does.
"""
from __future__ import annotations

import math
import random
from collections import deque

from plant_emulator.config import SensorConfig


def quantise(x: float, q: float) -> float:
    """``x`` to the nearest multiple of ``q`` (``q`` 0: as it is); a non-finite ``x / q`` is returned as it is."""
    return round(x / q) * q if q > 0.0 and math.isfinite(x / q) else x


class SensorModel:
    """Turns the plant's true ``(y, ẏ, P1, P2)`` into what the rig's sensors report."""

    def __init__(self, cfg: SensorConfig):
        self.cfg = cfg
        self.rng = random.Random(cfg.seed)
        self.qp = cfg.position_resolution_m
        self.qv = cfg.velocity_resolution_m_s
        self.qpr = cfg.pressure_resolution_pa
        self.pmax = cfg.pressure_full_scale_pa
        self.pipe: deque = deque()

    def reset(self) -> None:
        self.rng.seed(self.cfg.seed)
        self.pipe.clear()

    def sample(self, y: float, v: float, p1: float, p2: float) -> tuple[float, float, float, float]:
        cfg = self.cfg
        if cfg.position_noise_m:
            y += self.rng.gauss(0.0, cfg.position_noise_m)
        if cfg.velocity_noise_m_s:
            v += self.rng.gauss(0.0, cfg.velocity_noise_m_s)
        if cfg.pressure_noise_pa:
            p1 += self.rng.gauss(0.0, cfg.pressure_noise_pa)
            p2 += self.rng.gauss(0.0, cfg.pressure_noise_pa)
        pmax = self.pmax
        p1 = 0.0 if p1 < 0.0 else (pmax if p1 > pmax else p1)
        p2 = 0.0 if p2 < 0.0 else (pmax if p2 > pmax else p2)
        # quantise(), inlined; ``x.__round__()`` is what ``round(x)`` calls, so the same bits
        # (without the builtin's argument parsing and special-method look-up).
        q, qv, qpr = self.qp, self.qv, self.qpr
        try:
            out = ((y / q).__round__() * q if q > 0.0 else y, (v / qv).__round__() * qv if qv > 0.0 else v,
                   (p1 / qpr).__round__() * qpr if qpr > 0.0 else p1,
                   (p2 / qpr).__round__() * qpr if qpr > 0.0 else p2)
        except (OverflowError, ValueError):
            # A non-finite state (a plant integrated past any use) is reported as it is,
            # instead of raising: a direct run ends as diverged, and the emulator node
            # publishes nothing for it (SENSOR_TIMEOUT on the controller).
            out = (quantise(y, q), quantise(v, qv), quantise(p1, qpr), quantise(p2, qpr))
        n = cfg.latency_samples
        if n == 0:
            return out
        self.pipe.append(out)
        if len(self.pipe) <= n:
            return self.pipe[0]
        return self.pipe.popleft()

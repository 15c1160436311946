"""Steady-window honesty checks of a closed-loop run: saturation and limit cycles.

A run is not healthy just because its error stayed below a divergence
threshold: a loop that bangs the valve between its limits, or that sustains
an oscillation well above its noise, tracks "within bounds" and is broken.
:func:`steady_window_checks` looks at the steady window of the command and
the error and reports

- ``steady_saturated_fraction``: share of steady samples with the command on
  the valve limit;
- ``saturation_entries_per_s``: how often the command *enters* a limit; a
  reference that is simply demanding saturates at its own pace (a few times
  per period of the motion), a limit cycle tens of times per second;
- ``oscillation_*``: the strongest spectral line of the command and of the
  error above ``min_frequency_hz``, with its ratio to the median of the band
  (the noise floor), measured in both halves of the window.  "Sustained"
  means both halves show the same line and it is still above its floor in
  the window's last quarter (a ring that dies out within the window is not a
  cycle; one that grows is), and a half's largest bin is no line if it is the
  band's first and the spectrum still falls into it (the slow error's tail
  cut by the band's edge).  Only lines of at least
  ``MIN_LINE_PERIODS`` periods per half are judged: the band starts at
  max(``min_frequency_hz``, 3 / half-window), so a short window judges only
  the frequencies it can resolve (40 Hz and up for a 0.15 s window).

Thresholds (documented in docs/controller.md, tested in tests/test_metrics.py):

- saturation limit cycle: more than 1 % of the steady samples saturated *and*
  more than 1 entry per second;
- oscillation: a line at least 10× the band's median amplitude in both
  halves, at the same frequency within 10 %, and larger than an absolute floor
  (0.05 × valve limit, or 0.5 V without a limit, for the command; for the
  error 2 µm and 5 % of the steady maximum error, so that a ripple has to be
  a visible part of the error, not a trace on it).  For white noise the largest of ~2500 bins is about 3.4× the
  median, so 10× is "well above the noise"; the floors keep a clean loop's
  tiny, structured residue (quantisation, friction reversals) from counting.
- the band of a half window of length T starts at max(5 Hz, 3 / T): a
  half that holds fewer than 3 periods of a frequency cannot show it as a
  repeating line, and the first two bins above DC are the Hann window's main
  lobe of the slow tracking error (the trajectory, the start-up), which a
  short run's window does not hold a period of.  Without this a 0.3 s run's
  0.15 s window (bins of 13.3 Hz) called a healthy PID's slow error a 13 Hz
  "limit cycle".  For halves longer than 0.4 s (a steady window over 0.8 s)
  the band holds exactly the bins of the 5 Hz one.  A half needs at least
  32 samples (at 1 kHz: lines from 94 Hz up, such as the paper's ARCNN's
  120 Hz, 148 V oscillation in a 0.2 s run); below that only saturation and
  runaway are judged.

Pure numpy on recorded arrays; not on any loop path.
"""
from __future__ import annotations

import math

import numpy as np

SATURATED_FRACTION_LIMIT = 0.01
SATURATION_ENTRIES_PER_S_LIMIT = 1.0
LINE_TO_FLOOR_RATIO = 10.0
COMMAND_LINE_FLOOR_FRACTION = 0.05
COMMAND_LINE_FLOOR_V = 0.5
ERROR_LINE_FLOOR_M = 2e-6
ERROR_LINE_FLOOR_FRACTION = 0.05
MIN_FREQUENCY_HZ = 5.0
#: Fewest periods of a line each half of the steady window must hold for it to be judged.
MIN_LINE_PERIODS = 3.0
#: Fewest samples per half for a spectrum at all (fewer: no line is judged; saturation still is).
MIN_HALF_SAMPLES = 32


def _line(x: np.ndarray, ts: float, f_lo: float) -> tuple[float, float, float, bool]:
    """(amplitude, frequency, ratio to the band median, whether it is a peak) of the strongest
    bin above ``f_lo``."""
    n = len(x)
    if n < MIN_HALF_SAMPLES:
        return 0.0, 0.0, 0.0, False
    x = x - np.mean(x)
    w = np.hanning(n)
    amp = 2.0 * np.abs(np.fft.rfft(x * w)) / np.sum(w)  # a sine of amplitude A peaks near A
    f = np.fft.rfftfreq(n, ts)
    band = f >= f_lo
    if np.count_nonzero(band) < 8:
        return 0.0, 0.0, 0.0, False
    a = amp[band]
    k = int(np.argmax(a))
    edge = int(np.argmax(band))
    # The largest bin the band's first, the spectrum still falling into it: the tail of the slow
    # error (a loop's noise-driven wander, the trajectory's leakage) cut by the band's edge, no
    # peak.  (Its amplitude is still what the metrics report: only its verdict changes.)
    is_peak = not (k == 0 and edge > 0 and amp[edge - 1] > a[0])
    floor = float(np.median(a))
    # Hann spreads a line over ~3 bins: sum them in power for the amplitude.
    peak = float(np.sqrt(np.sum(a[max(0, k - 1): k + 2] ** 2) / 1.5))
    return peak, float(f[band][k]), (peak / floor if floor > 0.0 else np.inf), is_peak


def judged_min_frequency_hz(n: int, ts: float, f_lo: float = MIN_FREQUENCY_HZ) -> float:
    """Lowest line frequency a steady window of ``n`` samples judges (each half holds 3 periods of it).

    The margin (1 - 1e-9) keeps the bin at exactly 3 / half in the band despite rounding.
    """
    half_s = (n // 2) * ts
    if half_s <= 0.0:
        return math.inf
    return max(f_lo, MIN_LINE_PERIODS / half_s * (1.0 - 1e-9))


def _amplitude_at(x: np.ndarray, ts: float, f_hz: float, spread_hz: float) -> float:
    """Amplitude of ``x``'s component near ``f_hz`` (Hann-windowed projection, the largest of
    ``f_hz`` and ``f_hz ± spread_hz``: the halves give the frequency to within half their bin)."""
    x = x - np.mean(x)
    w = np.hanning(len(x))
    t = np.arange(len(x)) * ts
    wx = w * x
    return max(2.0 * abs(np.sum(wx * np.exp(-2j * np.pi * f * t))) / np.sum(w)
               for f in (f_hz - spread_hz, f_hz, f_hz + spread_hz))


def _still_there_at_the_end(x: np.ndarray, ts: float, f_hz: float, floor: float) -> bool:
    """The line is above its floor in the window's last quarter (at least 3 of its periods).

    Both halves showing a line does not make it sustained: a ring excited once
    in the window (a PID's hydraulic mode after a friction reversal) shows in
    both and has died out by the end.  A limit cycle is still there, whether
    its amplitude follows the trajectory or grows (an instability building).
    """
    n = len(x)
    half = n // 2
    tail = max(n // 4, int(math.ceil(MIN_LINE_PERIODS / (f_hz * ts))))
    if tail >= half:
        return True  # the second half is the last segment that holds 3 periods: judged already
    spread = 0.25 / (half * ts)  # half of the halves' half-bin
    return _amplitude_at(x[n - tail:], ts, f_hz, spread) >= floor


def _sustained_line(x: np.ndarray, ts: float, f_lo: float, floor: float) -> tuple[bool, float, float]:
    half = len(x) // 2
    f_lo = judged_min_frequency_hz(len(x), ts, f_lo)
    a1, f1, r1, peak1 = _line(x[:half], ts, f_lo)
    a2, f2, r2, peak2 = _line(x[half:], ts, f_lo)
    same = f1 > 0.0 and abs(f1 - f2) <= 0.1 * max(f1, f2)
    f = 0.5 * (f1 + f2)
    found = (same and peak1 and peak2 and min(r1, r2) >= LINE_TO_FLOOR_RATIO and min(a1, a2) >= floor
             and _still_there_at_the_end(x, ts, f, floor))
    return bool(found), min(a1, a2), f


def steady_window_checks(t: np.ndarray, error_m: np.ndarray, command_v: np.ndarray, period_s: float,
                         steady_start_s: float, valve_limit_v: float,
                         min_frequency_hz: float = MIN_FREQUENCY_HZ) -> dict:
    """The steady-window keys of ``sim --json`` (see the module docstring)."""
    steady = t >= steady_start_s - 1e-12
    e = np.asarray(error_m[steady], dtype=float)
    u = np.asarray(command_v[steady], dtype=float)
    if not (len(u) and np.all(np.isfinite(u)) and np.all(np.isfinite(e))):
        # A run that did not reach (or survive) its steady window is a runaway, not a cycle.
        return {"steady_saturated_fraction": None, "saturation_entries_per_s": None,
                "oscillation_command_v": None, "oscillation_error_m": None, "oscillation_frequency_hz": None,
                "limit_cycle": False}
    duration = len(u) * period_s
    if valve_limit_v > 0.0:
        on = valve_limit_v * (1.0 - 1e-9)
        high, low = u >= on, u <= -on
        frac = float(np.mean(high | low))
        # Entries into either limit: a bang-bang between them enters one each swing.
        entries = int(np.count_nonzero(high[1:] & ~high[:-1]) + np.count_nonzero(low[1:] & ~low[:-1]))
    else:
        frac, entries = 0.0, 0
    rate = entries / duration if duration > 0 else 0.0
    u_floor = COMMAND_LINE_FLOOR_FRACTION * valve_limit_v if valve_limit_v > 0.0 else COMMAND_LINE_FLOOR_V
    u_line, u_amp, u_f = _sustained_line(u, period_s, min_frequency_hz, u_floor)
    e_floor = max(ERROR_LINE_FLOOR_M, ERROR_LINE_FLOOR_FRACTION * float(np.max(np.abs(e))))
    e_line, e_amp, e_f = _sustained_line(e, period_s, min_frequency_hz, e_floor)
    saturating = frac > SATURATED_FRACTION_LIMIT and rate > SATURATION_ENTRIES_PER_S_LIMIT
    freq = u_f if u_line else (e_f if e_line else None)
    return {
        "steady_saturated_fraction": frac,
        "saturation_entries_per_s": rate,
        "oscillation_command_v": u_amp,
        "oscillation_error_m": e_amp,
        "oscillation_frequency_hz": freq,
        "limit_cycle": bool(saturating or u_line or e_line),
    }

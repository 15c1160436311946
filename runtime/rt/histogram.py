"""Log-linear latency histograms: fixed buckets, O(1) loop-path record, snapshots for housekeeping.

Loop path: :meth:`Histogram.record` only (no allocation, no locks).
"""
from __future__ import annotations

import bisect
import itertools
import math
from dataclasses import dataclass
from typing import Any

NS_PER_S = 1_000_000_000


# --------------------------------------------------------------------------- histogram
_SUB_BITS = 6                      # 64 sub-buckets per octave -> <= 1/64 relative width
_SUB = 1 << _SUB_BITS              # 64
_LINEAR = 2 * _SUB                 # values below 128 ns get 1 ns buckets
_MAX_BITS = 31                     # values < 2**31 ns (~2.15 s) are bucketed exactly
_N_BUCKETS = (_MAX_BITS - _SUB_BITS) * _SUB + _SUB  # index of the overflow bucket
_SIZE = _N_BUCKETS + 1


def _bucket_index(v: int) -> int:
    if v < _LINEAR:
        return v if v > 0 else 0
    e = v.bit_length() - (_SUB_BITS + 1)
    i = (e << _SUB_BITS) + (v >> e)
    return i if i < _N_BUCKETS else _N_BUCKETS


def _bucket_bounds(i: int) -> tuple[int, float]:
    """``[lo, hi)`` of bucket ``i`` in ns (``hi`` is ``inf`` for the overflow)."""
    if i >= _N_BUCKETS:
        return 1 << _MAX_BITS, math.inf
    if i < _LINEAR:
        return i, i + 1
    e = (i >> _SUB_BITS) - 1
    m = i - (e << _SUB_BITS)
    return m << e, (m + 1) << e


_LOWER = [_bucket_bounds(i)[0] for i in range(_SIZE)]
_UPPER = [_bucket_bounds(i)[1] for i in range(_SIZE)]

#: Display bins (1-2-5 series, ns) used for text bars and the JSON ``bins``.
DISPLAY_EDGES_NS: tuple[int, ...] = tuple(
    m * 10**k for k in range(3, 9) for m in (1, 2, 5)
) + (NS_PER_S,)
_DISPLAY_MAP = [bisect.bisect_right(DISPLAY_EDGES_NS, lo) for lo in _LOWER]


@dataclass(frozen=True)
class HistogramSnapshot:
    """An immutable copy of a :class:`Histogram` (made off the loop path)."""

    counts: tuple[int, ...]
    count: int
    total_ns: int
    max_ns: int
    min_ns: int

    def percentile(self, p: float) -> int | None:
        """Upper bound (ns) of the bucket holding the ``p``-th percentile sample.

        Conservative by at most one bucket width (~1.6 %), never above the
        exact recorded maximum.  ``None`` when empty.
        """
        n = sum(self.counts)
        if n == 0:
            return None
        rank = max(1, math.ceil(p / 100.0 * n))
        cum = list(itertools.accumulate(self.counts))
        i = bisect.bisect_left(cum, rank)
        hi = _UPPER[i]
        if hi == math.inf:
            return self.max_ns
        return min(int(hi) - 1, self.max_ns)  # largest value the bucket can hold

    @property
    def mean_ns(self) -> float | None:
        return self.total_ns / self.count if self.count else None

    def minus(self, older: "HistogramSnapshot") -> "HistogramSnapshot":
        """Samples recorded since ``older`` (max/min are the window's bucket bounds)."""
        counts = tuple(a - b for a, b in zip(self.counts, older.counts))
        nz = [i for i, c in enumerate(counts) if c > 0]
        if not nz:
            return HistogramSnapshot(counts, 0, 0, 0, 0)
        top = _UPPER[nz[-1]]
        hi = self.max_ns if top == math.inf else min(self.max_ns, int(top) - 1)
        lo = _LOWER[nz[0]]
        return HistogramSnapshot(counts, self.count - older.count, self.total_ns - older.total_ns, hi, lo)

    def bins(self) -> list[int]:
        """Counts per display bin: ``[<1µs, 1-2µs, 2-5µs, ... 500ms-1s, >=1s]``."""
        out = [0] * (len(DISPLAY_EDGES_NS) + 1)
        for i, c in enumerate(self.counts):
            if c:
                out[_DISPLAY_MAP[i]] += c
        return out

    def stats_us(self) -> dict[str, Any]:
        def us(v: int | None) -> float | None:
            return None if v is None else round(v / 1000.0, 3)

        return {
            "count": self.count,
            "p50": us(self.percentile(50)),
            "p99": us(self.percentile(99)),
            "p99_9": us(self.percentile(99.9)),
            "max": us(self.max_ns) if self.count else None,
            "mean": None if self.mean_ns is None else round(self.mean_ns / 1000.0, 3),
        }


class Histogram:
    """Preallocated log-linear histogram of non-negative nanosecond values.

    Buckets: 1 ns wide below 128 ns, then 64 per octave (width <= 1/64 of the
    value) up to 2**31 ns (~2.15 s), plus one overflow bucket; 1665 ints.
    ``record`` is O(1): a ``bit_length`` and a shift, no allocation other than
    ints.  Negative values are clamped to 0.  Exact ``max``/``min``/``count``
    and sum are kept beside the buckets.
    """

    __slots__ = ("_counts", "count", "total_ns", "max_ns", "min_ns")

    def __init__(self) -> None:
        self._counts = [0] * _SIZE
        self.count = 0
        self.total_ns = 0
        self.max_ns = 0
        self.min_ns = 0

    def record(self, v: int) -> None:
        """Loop path: add one sample (ns)."""
        if v < _LINEAR:
            if v < 0:
                v = 0
            i = v
        else:
            e = v.bit_length() - 7
            i = (e << 6) + (v >> e)
            if i > _N_BUCKETS:
                i = _N_BUCKETS
        self._counts[i] += 1
        if self.count == 0 or v < self.min_ns:
            self.min_ns = v
        self.count += 1
        self.total_ns += v
        if v > self.max_ns:
            self.max_ns = v

    def snapshot(self) -> HistogramSnapshot:
        # tuple(list) is one C call under the GIL: the buckets are consistent
        # among themselves; count/total/max may be one sample apart (torn read).
        counts = tuple(self._counts)
        return HistogramSnapshot(counts, self.count, self.total_ns, self.max_ns, self.min_ns)

    def reset(self) -> None:
        counts = self._counts
        for i in range(_SIZE):
            counts[i] = 0
        self.count = 0
        self.total_ns = 0
        self.max_ns = 0
        self.min_ns = 0

    def percentile(self, p: float) -> int | None:
        return self.snapshot().percentile(p)

    @property
    def max(self) -> int:
        return self.max_ns

    def __len__(self) -> int:
        return self.count

"""What a plot can show of a long table, in bounded memory: envelopes per time bucket, and spans.

A PNG 1200 pixels wide cannot show 432,001 samples (12 hours at 10 Hz), and matplotlib given them
all holds hundreds of MB. So the plots stream the table's blocks (:mod:`jsbnav.records.reading`)
through these:

- :class:`Envelope`: the time axis cut into ``buckets`` equal buckets (a few per pixel column);
  of each bucket it keeps the rows of its first and last sample and, for every series, of its
  smallest and largest value (the M4 decimation of Jugel et al., VLDB 2014). A line through the
  rows kept covers, in every pixel column, the same vertical extent as a line through all the
  samples: a spike of one sample, or a fault of a few, stays on the plot. At most
  ``(2 + 2 * series) * buckets`` rows are kept, whatever the length of the flight.
- :class:`Spans`: the [start, end) stretches where a condition holds (a failure, an outage),
  each at least ``min_width_s`` wide and merged with the next one when less than that apart, so
  that a fault of one sample is still a visible band and a flickering one is one band, not a
  million: at most (flight length / min_width_s) spans.

NaN values are ignored by the minima and maxima; a bucket with only NaN keeps its first and last
rows (a gap in the line).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Envelope", "Spans"]


class Envelope:
    """The M4 envelope of one or more series sharing a time axis, fed a block of rows at a time."""

    def __init__(self, start_s: float, end_s: float, buckets: int, series: int):
        """Buckets of (end_s - start_s) / buckets seconds from start_s; rows outside go to the
        first or the last bucket. ``series``: how many value columns each :meth:`add` gives."""
        if buckets < 1 or series < 1:
            raise ValueError(f"an envelope needs at least one bucket and one series, got {buckets} and {series}")
        self.start_s, self.buckets, self.series = float(start_s), int(buckets), int(series)
        span_s = float(end_s) - self.start_s
        self.bucket_s = span_s / self.buckets if span_s > 0 and math.isfinite(span_s) else math.inf
        self._done: list[np.ndarray] = []  # rows (time, *values) of finished buckets, in time order
        self._open = np.empty((0, 1 + self.series))  # the kept rows of the bucket still filling
        self._open_bucket = -1

    def _bucket(self, time_s: np.ndarray) -> np.ndarray:
        if math.isinf(self.bucket_s):
            return np.zeros(time_s.shape, dtype=np.int64)
        k = np.floor((time_s - self.start_s) / self.bucket_s)
        return np.clip(np.nan_to_num(k, nan=0.0), 0, self.buckets - 1).astype(np.int64)

    def add(self, time_s, *values) -> None:
        """The next rows, in time order: their times and one array per series."""
        if len(values) != self.series:
            raise ValueError(f"this envelope has {self.series} series, got {len(values)}")
        rows = np.column_stack([np.asarray(time_s, dtype=float), *(np.asarray(v, dtype=float) for v in values)])
        if rows.shape[0] == 0:
            return
        bucket = self._bucket(rows[:, 0])
        if self._open.shape[0]:  # the open bucket's rows first: a bucket's envelope is that of its kept rows and the new ones
            rows = np.concatenate((self._open, rows))
            bucket = np.concatenate((np.full(self._open.shape[0], self._open_bucket), bucket))
        bucket = np.maximum.accumulate(bucket)  # times out of order stay in the bucket reached
        kept = _m4(bucket, rows[:, 1:])
        last = bucket[-1]
        closed = bucket[kept] != last
        self._done.append(rows[kept[closed]])
        self._open, self._open_bucket = rows[kept[~closed]], last

    def rows(self) -> tuple[np.ndarray, ...]:
        """(time_s, *series) of the rows kept, in time order."""
        table = np.concatenate([*self._done, self._open]) if self._done or self._open.shape[0] else np.empty((0, 1 + self.series))
        return tuple(table[:, i] for i in range(table.shape[1]))


def _m4(bucket: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The indices (sorted) of each bucket's first and last row and of each column's first
    smallest and first largest value in it; ``bucket`` is non-decreasing."""
    n = bucket.shape[0]
    starts = np.flatnonzero(np.concatenate(([True], bucket[1:] != bucket[:-1])))
    ends = np.append(starts[1:], n)  # exclusive
    group = np.repeat(np.arange(starts.size), ends - starts)
    position = np.arange(n)
    keep = [starts, ends - 1]
    with np.errstate(invalid="ignore"):
        for column in values.T:
            for reduce in (np.fmin, np.fmax):
                extreme = reduce.reduceat(column, starts)
                at = np.minimum.reduceat(np.where(column == extreme[group], position, n), starts)
                keep.append(np.where(at < ends, at, starts))  # a bucket of NaN only: its first row
    return np.unique(np.concatenate(keep))


class Spans:
    """The [start, end) stretches where a per-sample condition holds, fed a block of rows at a
    time; a stretch ends at the first sample without it (or one period after the last sample)."""

    def __init__(self, sample_period_s: float, min_width_s: float = 0.0):
        self.sample_period_s = float(sample_period_s)
        self.min_width_s = float(min_width_s)
        self._starts = np.empty(0)  # the merged stretches so far
        self._ends = np.empty(0)
        self._since: float | None = None  # the start of the stretch still open
        self._last_s: float | None = None

    def _merge(self, starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The stretches so far and these (later ones), widened to min_width_s and merged when less than that apart."""
        starts = np.concatenate((self._starts, starts))
        ends = np.concatenate((self._ends, np.maximum(ends, starts[self._starts.size:] + self.min_width_s)))
        if starts.size < 2:
            return starts, ends
        reach = np.maximum.accumulate(ends)
        new = np.concatenate(([True], starts[1:] - reach[:-1] >= self.min_width_s))
        first = np.flatnonzero(new)
        return starts[first], np.maximum.reduceat(ends, first)

    def add(self, time_s, active) -> None:
        t = np.asarray(time_s, dtype=float)
        a = np.asarray(active, dtype=bool)
        if t.size == 0:
            return
        edges = np.diff(a.astype(np.int8), prepend=np.int8(self._since is not None))
        starts = t[edges > 0]
        if self._since is not None:
            starts = np.concatenate(([self._since], starts))
        ends = t[edges < 0]  # each closes the start before it
        self._starts, self._ends = self._merge(starts[:ends.size], ends)
        self._since = float(starts[-1]) if starts.size > ends.size else None
        self._last_s = float(t[-1])

    def spans(self) -> list[tuple[float, float]]:
        """The stretches so far, a stretch still open ending one period after the last sample."""
        starts, ends = self._starts, self._ends
        if self._since is not None:
            starts, ends = self._merge(np.array([self._since]), np.array([self._last_s + self.sample_period_s]))
        return list(zip(starts.tolist(), ends.tolist()))

"""The plots' decimation keeps every extreme a pixel column shows, in a bounded number of points."""

from __future__ import annotations

import numpy as np
import pytest

from jsbnav.records.decimate import Envelope, Spans

PERIOD_S = 0.1


def bucket_of(time_s: np.ndarray, start_s: float, end_s: float, buckets: int) -> np.ndarray:
    return np.clip(np.floor((time_s - start_s) / ((end_s - start_s) / buckets)), 0, buckets - 1).astype(int)


def fed(envelope: Envelope, time_s, *series, block: int) -> tuple[np.ndarray, ...]:
    for i in range(0, time_s.size, block):
        envelope.add(time_s[i:i + block], *(s[i:i + block] for s in series))
    return envelope.rows()


@pytest.mark.parametrize("block", [13, 997, 10**6])
def test_every_bucket_keeps_its_first_last_smallest_and_largest_values(block):
    rng = np.random.default_rng(7)
    n, buckets = 50_001, 500
    t = np.arange(n) * PERIOD_S
    spiky = rng.normal(size=n)
    spiky[[12_345, 40_000]] = [40.0, -35.0]  # one-sample spikes
    walk = np.cumsum(rng.normal(size=n))
    walk[5000:5100] = np.nan  # a gap
    rows = fed(Envelope(t[0], t[-1], buckets, 2), t, spiky, walk, block=block)
    kept_t, kept_spiky, kept_walk = rows
    assert kept_t.size <= (2 + 2 * 2) * buckets  # bounded, whatever the length
    assert np.all(np.diff(kept_t) > 0)  # in time order, each row once
    b, kept_b = bucket_of(t, t[0], t[-1], buckets), bucket_of(kept_t, t[0], t[-1], buckets)
    for k in range(buckets):
        inside, kept = b == k, kept_b == k
        assert kept_t[kept][[0, -1]].tolist() == t[inside][[0, -1]].tolist()
        for series, kept_series in ((spiky, kept_spiky), (walk, kept_walk)):
            for extreme in (np.fmax.reduce, np.fmin.reduce):  # NaN ignored; NaN for a bucket of NaN only
                assert np.array_equal(extreme(kept_series[kept]), extreme(series[inside]), equal_nan=True)
    assert kept_spiky.max() == 40.0 and kept_spiky.min() == -35.0
    # the rows kept are rows of the table: each series' value at its own time
    at = np.searchsorted(t, kept_t)
    assert np.array_equal(spiky[at], kept_spiky) and np.array_equal(walk[at], kept_walk, equal_nan=True)


def test_a_week_of_samples_is_a_few_thousand_points():
    buckets = 2420
    envelope = Envelope(0.0, 7 * 86400.0, buckets, 1)
    rng = np.random.default_rng(1)
    for day in range(7):  # a day's samples at a time: never more than one block of the flight in memory
        t = day * 86400.0 + np.arange(864_000) * PERIOD_S
        envelope.add(t, rng.normal(size=t.size))
    assert envelope.rows()[0].size <= 4 * buckets


def test_an_all_nan_bucket_keeps_its_gap():
    t = np.arange(100) * PERIOD_S
    y = np.where((t >= 3.0) & (t < 6.0), np.nan, 1.0)
    _, kept = fed(Envelope(t[0], t[-1], 10, 1), t, y, block=7)
    assert np.isnan(kept).any() and np.nanmax(kept) == 1.0


def old_failure_intervals(time_s, failure, sample_period_s):
    """The ground-speed plot's intervals before the plot streamed (jsbnav.records.plot at 9df7c5c)."""
    intervals, start = [], None
    for t, lam in zip(time_s, failure):
        if lam and start is None:
            start = t
        elif not lam and start is not None:
            intervals.append((start, t))
            start = None
    if start is not None:
        intervals.append((start, time_s[-1] + sample_period_s))
    return intervals


@pytest.mark.parametrize("block", [13, 333, 10**6])
def test_spans_are_the_exact_intervals_and_at_least_a_pixel_wide_when_asked(block):
    rng = np.random.default_rng(3)
    t = np.arange(50_000) * PERIOD_S
    active = rng.random(t.size) < 0.002
    active[200:300] = True
    active[-5:] = True  # open at the end: one period after the last sample
    spans = Spans(PERIOD_S)
    for i in range(0, t.size, block):
        spans.add(t[i:i + block], active[i:i + block])
    assert spans.spans() == old_failure_intervals(t.tolist(), active.tolist(), PERIOD_S)
    pixel_s = t[-1] / 1210
    wide = Spans(PERIOD_S, pixel_s)
    for i in range(0, t.size, block):
        wide.add(t[i:i + block], active[i:i + block])
    got = wide.spans()
    assert len(got) <= t[-1] / pixel_s + 1
    assert all(b - a >= pixel_s * (1 - 1e-12) for a, b in got)  # (a + w) - a may round below w
    assert all(start - end >= pixel_s for (_, end), (start, _) in zip(got, got[1:]))  # merged when closer than a pixel
    for a, b in old_failure_intervals(t.tolist(), active.tolist(), PERIOD_S):  # every interval inside one band
        assert any(lo <= a and b <= hi for lo, hi in got)

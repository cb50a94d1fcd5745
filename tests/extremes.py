"""The check that a min/max decimated view keeps every channel's extremes, computed from the
documented bucket rule and the full-rate data alone (not from the code under test)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = ["assert_every_bucket_extreme"]


def assert_every_bucket_extreme(
    full_ticks: np.ndarray,
    full: Mapping[str, np.ndarray],
    ticks: np.ndarray,
    shown: Mapping[str, np.ndarray],
    max_points: int,
    channels: int | None = None,
) -> None:
    """``shown`` (values at ``ticks``) is ``full`` (values at every tick of ``full_ticks``)
    decimated to ``max_points``: true samples only, at most ``max_points`` of them, and for
    every channel and every bucket (``max_points // (2 * channels)`` buckets, bucket ``k``
    starting at sample ``k * n // buckets``) exactly that bucket's full-rate minimum and maximum.
    ``channels``: how many were decimated together (default: those in ``shown``).
    """
    full_ticks, ticks = np.asarray(full_ticks), np.asarray(ticks)
    n = full_ticks.size
    assert ticks.size <= max(max_points, 0) and np.all(np.diff(ticks) > 0), "at most max_points times, strictly in time order"
    at = np.searchsorted(full_ticks, ticks)
    assert np.array_equal(full_ticks[np.minimum(at, n - 1)], ticks), "every time is a stored sample's"
    for name, values in shown.items():
        np.testing.assert_array_equal(np.asarray(values), np.asarray(full[name])[at], err_msg=f"{name}: not the true samples")
    if n <= max_points:
        assert ticks.size == n, "a range within max_points comes back whole"
        return
    buckets = max_points // (2 * (channels or len(shown)))
    starts = np.arange(buckets) * n // buckets
    bucket_of = np.searchsorted(starts, at, side="right") - 1
    for name, values in shown.items():
        values, reference = np.asarray(values), np.asarray(full[name])
        for k, (lo, hi) in enumerate(zip(starts, [*starts[1:], n])):
            kept = values[bucket_of == k]
            part = reference[lo:hi]
            assert kept.size, f"{name}: no sample of bucket {k}"
            assert (kept.min(), kept.max()) == (part.min(), part.max()), f"{name}, bucket {k} (samples {lo}..{hi - 1}): extremes lost"

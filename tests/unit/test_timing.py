"""The loop's timing statistics: bounded histograms whose percentiles stay within 0.5 %."""

import time
import tracemalloc

import numpy as np
import pytest

from loadsim.runtime import timing
from loadsim.runtime.timing import Histogram, Pacer, TimingStats


@pytest.mark.parametrize("seed", [1, 2])
def test_histogram_percentiles_are_within_half_a_percent_and_the_max_exact(seed):
    """On a long-tailed sample (jitter-like: mostly sub-microsecond, a few ms stalls) p50 and
    p99 are within 0.5 % of the nearest-rank values, the maximum exact."""
    rng = np.random.default_rng(seed)
    values = np.concatenate([rng.lognormal(-1.5, 1.0, 200_000), rng.uniform(50, 5000, 300)])
    histogram = Histogram()
    for value in values:
        histogram.add(float(value))
    ordered = np.sort(values)
    for q in (0.5, 0.99):
        exact = ordered[int(np.ceil(q * values.size)) - 1]
        assert histogram.quantile(q) == pytest.approx(exact, rel=0.005)
    assert histogram.max == values.max() and histogram.count == values.size


def test_histogram_of_zeros_and_of_nothing():
    histogram = Histogram()
    assert histogram.percentiles() is None
    for _ in range(10):
        histogram.add(0.0)
    assert histogram.percentiles() == {"p50": 0.0, "p99": 0.0, "max": 0.0}


def test_timing_stats_stay_small_and_count_every_tick_at_4_khz():
    """Whatever the run's length and rate the statistics take a few kB (4 M ticks of float32
    arrays were 64 MB and 1000 s at 4 kHz); every tick is counted and summarised."""
    tracemalloc.start()
    try:
        stats = TimingStats(0.00025)
        for i in range(100_000):
            stats.add(0.00025 + (i % 5) * 1e-6, 20e-6, i % 1000 == 0, 2e-6, 5e-6, 40e-6 if i % 100 == 0 else 0.0)
        _, peak_bytes = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak_bytes < 1_000_000
    summary = stats.summary()
    assert summary["ticks"] == 100_000 and summary["late_ticks"] == 100
    assert summary["period_jitter_us"]["max"] == pytest.approx(4.0, rel=1e-6)
    assert summary["period_jitter_us"]["p50"] == pytest.approx(2.0, rel=0.005)
    assert summary["tick_cost_us"]["p99"] == pytest.approx(20.0, rel=0.005)
    assert summary["breakdown_us"]["flush"]["p50"] == pytest.approx(40.0, rel=0.005)


def test_the_pacer_warms_once_a_period_shortly_before_the_deadline():
    """``wait(warm)`` calls ``warm`` at most once per period (not when the sleep overshot its
    time), not before ``warm_lead_s`` ahead of the deadline and before it returns; without it
    the pacer waits as before."""
    pacer = Pacer(0.005, spin_s=3e-3, warm_lead_s=200e-6)
    pacer.restart()
    warmed = 0
    for _ in range(20):
        calls = []
        deadline_ns = pacer.deadline_ns + pacer.period_ns
        pacer.wait(lambda calls=calls: calls.append(time.perf_counter_ns()))
        returned_ns = time.perf_counter_ns()
        assert len(calls) <= 1 and all(deadline_ns - pacer.warm_lead_ns <= t <= returned_ns for t in calls)
        warmed += len(calls)
    assert warmed > 0  # a sleep overshoots by 2.8 ms only on a machine far too loaded for this test
    period_s, _ = pacer.wait()
    assert period_s > 0


def _quantile_over_every_bin(histogram: Histogram, q: float) -> float:
    """The quantile as a running sum over all bins gives it: the reference for the blocks' shortcut."""
    rank = max(1, int(np.ceil(q * histogram.count)))
    i = int(np.searchsorted(np.cumsum(histogram.counts), rank))
    return 0.0 if i == 0 else min(timing._LOW_US * np.exp((i - 0.5) / timing._PER_LOG), histogram.max)


@pytest.mark.parametrize("q", [0.0, 0.01, 0.5, 0.9, 0.99, 0.999, 1.0])
def test_a_quantile_through_the_block_counts_is_the_one_over_every_bin(q):
    """Values on block edges, in one block, across many and in the top bin: the same bin, so the same value."""
    rng = np.random.default_rng(3)
    edges = [timing._LOW_US * (1 + timing._RESOLUTION) ** (k << timing._BLOCK_SHIFT) for k in range(1, 30)]
    values = np.concatenate([rng.lognormal(0.0, 3.0, 5000), edges, [0.0] * 7, [2e6, 5e6]])
    histogram = Histogram()
    for value in values:
        histogram.add(float(value))
    assert sum(histogram.blocks) == histogram.count == values.size
    assert histogram.quantile(q) == pytest.approx(_quantile_over_every_bin(histogram, q), rel=1e-12)
    single = Histogram()
    single.add(3.0)
    assert single.quantile(q) == pytest.approx(3.0, rel=0.005)

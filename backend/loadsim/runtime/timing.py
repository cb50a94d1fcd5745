"""Pacing at absolute deadlines and the loop's timing statistics.

Sleep most of each period, spin the last ``spin_s`` to the deadline: a busy spin under
SCHED_FIFO would starve a 2-core machine. Real-time privileges (core pinning, SCHED_FIFO,
mlockall) are requested when asked and reported as granted or not.
"""

from __future__ import annotations

import bisect
import ctypes
import ctypes.util
import itertools
import math
import os
import time
from collections.abc import Callable

__all__ = ["Histogram", "Pacer", "TimingStats", "request_realtime"]


def request_realtime(cpu: int | None = None, priority: int = 50) -> dict[str, str]:
    """Pin to ``cpu``, ask for SCHED_FIFO and mlockall; say for each whether it was granted."""
    granted = {}
    try:
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})
            granted["cpu_affinity"] = f"cpu {cpu}"
    except OSError as exc:
        granted["cpu_affinity"] = f"refused ({exc.strerror})"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        granted["scheduler"] = f"SCHED_FIFO {priority}"
    except (OSError, AttributeError) as exc:
        granted["scheduler"] = f"SCHED_OTHER (SCHED_FIFO refused: {getattr(exc, 'strerror', exc)})"
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    mcl_current, mcl_future = 1, 2
    if libc.mlockall(mcl_current | mcl_future) == 0:
        granted["memory"] = "locked (mlockall)"
    else:
        granted["memory"] = f"not locked (mlockall: {os.strerror(ctypes.get_errno())})"
    return granted


#: Histogram bins of the timing statistics: bin 0 holds values up to ``_LOW_US`` (1 ns, the
#: clock's resolution: in practice exact zeros), bin i >= 1 values in [_LOW_US r^(i-1),
#: _LOW_US r^i) with r = 1 + ``_RESOLUTION``, the top one all from 1 s up. A percentile is
#: its bin's geometric middle: within 0.5 % of the value.
_LOW_US = 0.001
_RESOLUTION = 0.01
_PER_LOG = 1 / math.log1p(_RESOLUTION)
_BINS = int(math.log(1e6 / _LOW_US) * _PER_LOG) + 2
#: The bins are also counted in blocks of 2**_BLOCK_SHIFT, so that a quantile sums some 30
#: block counts and one block's 64 bins instead of all 2000-odd bins.
_BLOCK_SHIFT = 6


class Histogram:
    """Counts of non-negative values (us) in log-spaced bins, and their exact maximum.

    Bounded whatever the run's length or rate (a few kB), where an array of every tick's
    value grows with both (4 M ticks are 1000 s at 4 kHz).
    """

    __slots__ = ("blocks", "count", "counts", "max")

    def __init__(self):
        self.counts = [0] * _BINS
        self.blocks = [0] * ((_BINS >> _BLOCK_SHIFT) + 1)
        self.count = 0
        self.max = 0.0

    def add(self, value_us: float) -> None:
        if value_us > _LOW_US:
            i = min(int(math.log(value_us / _LOW_US) * _PER_LOG) + 1, _BINS - 1)
            if value_us > self.max:
                self.max = value_us
        else:
            i = 0
        self.counts[i] += 1
        self.blocks[i >> _BLOCK_SHIFT] += 1
        self.count += 1

    def quantile(self, q: float, block_sums: list[int] | None = None) -> float:
        """The value below which a fraction ``q`` of the values lie (nearest rank), within 0.5 %;
        ``block_sums``: the block counts' running sum, if made already."""
        rank = max(1, math.ceil(q * self.count))
        # Sums in C and bisections over the blocks, then over one block's bins: a few us. A sum
        # over every bin took 30 us a quantile, and made the status (ten of them) cost 0.35 ms.
        block_sums = block_sums or list(itertools.accumulate(self.blocks))
        block = bisect.bisect_left(block_sums, rank)
        start = block << _BLOCK_SHIFT
        within = list(itertools.accumulate(self.counts[start : start + (1 << _BLOCK_SHIFT)]))
        i = start + bisect.bisect_left(within, rank - (block_sums[block - 1] if block else 0))
        return 0.0 if i == 0 else min(_LOW_US * math.exp((i - 0.5) / _PER_LOG), self.max)

    def percentiles(self) -> dict[str, float] | None:
        """p50, p99 and max; None without a value."""
        if not self.count:
            return None
        block_sums = list(itertools.accumulate(self.blocks))
        return {"p50": self.quantile(0.5, block_sums), "p99": self.quantile(0.99, block_sums), "max": self.max}


class TimingStats:
    """Period jitter, lateness and tick cost of a run, kept in bounded histograms.

    A tick's cost is broken down into its compiled part (``kernel``), and apart from it the
    worker's Python between ticks (``between``) and its journal flushes (``flush``, counted
    only on the ticks that flushed).
    """

    def __init__(self, period_s: float):
        self.period_s = period_s
        self._jitter_us = Histogram()
        self._cost_us = Histogram()
        self._kernel_us = Histogram()
        self._between_us = Histogram()
        self._flush_us = Histogram()
        self.late_ticks = 0

    @property
    def count(self) -> int:
        """Ticks measured."""
        return self._jitter_us.count

    def add(self, period_s: float, cost_s: float, late: bool, kernel_s: float = 0.0, between_s: float = 0.0, flush_s: float = 0.0) -> None:
        self._jitter_us.add(abs(period_s - self.period_s) * 1e6)
        self._cost_us.add(cost_s * 1e6)
        self._kernel_us.add(kernel_s * 1e6)
        self._between_us.add(between_s * 1e6)
        if flush_s:
            self._flush_us.add(flush_s * 1e6)
        self.late_ticks += late

    def summary(self) -> dict:
        """``period_jitter_us`` (|period - nominal|: p50, p99, max), late ticks, ``tick_cost_us``
        and its ``breakdown_us`` (kernel, between, flush: p50, p99, max), each within 0.5 %."""
        n = self.count
        if n == 0:
            return {"ticks": 0, "late_ticks": 0, "period_jitter_us": None, "tick_cost_us": None}
        return {
            "ticks": n,
            "late_ticks": int(self.late_ticks),
            "period_jitter_us": self._jitter_us.percentiles(),
            "tick_cost_us": {k: v for k, v in self._cost_us.percentiles().items() if k != "max"},
            "breakdown_us": {
                "kernel": self._kernel_us.percentiles(),
                "between": self._between_us.percentiles(),
                "flush": self._flush_us.percentiles(),
            },
        }


class Pacer:
    """Absolute deadlines every ``period_s``: sleep, then spin the last ``spin_s``; ``warm``,
    given to :meth:`wait`, is called in the spin ``warm_lead_s`` before the deadline (a sleep
    leaves the caches cold, and a tick after it cost several times a tick after a tick), and not
    at all when the sleep overshot that point. Under the server's load (bench_api's, four interleaved
    20 s runs each) a 30 us lead gave 4.5 late ticks (median), no rehearsal 8.5 and a 100 us lead 13;
    tick cost p99 11.0, 18.4 and 12.2 us; jitter p99 at the floor (0.1-0.2 us) in all three.

    With ``external`` the bench paces the loop (an I/O target whose frames arrive at its own
    rate, waited for in ``read``): the pacer does not sleep, it only measures. ``late_s`` is
    the lateness that counts a tick late, in seconds at any rate (0.5 ms is two periods at
    4 kHz); a spin longer than the period is cut to the period.
    """

    def __init__(self, period_s: float, spin_s: float = 150e-6, late_s: float = 0.0005, external: bool = False, warm_lead_s: float = 30e-6):
        self.external = external
        self.period_ns = round(period_s * 1e9)
        self.spin_ns = round(min(spin_s, period_s) * 1e9)
        self.warm_lead_ns = round(min(warm_lead_s, spin_s, period_s) * 1e9)
        self.late_ns = round(late_s * 1e9)
        self.deadline_ns = time.perf_counter_ns()
        self.last_wake_ns = self.deadline_ns

    def restart(self) -> None:
        """Make the next deadline one period from now."""
        self.deadline_ns = time.perf_counter_ns()
        self.last_wake_ns = self.deadline_ns

    def wait(self, warm: Callable[[], object] | None = None) -> tuple[float, bool]:
        """Sleep to the next deadline (calling ``warm`` shortly before it); return the measured
        period (s) and whether it was late.

        A tick later than a whole period is not made up: the deadline moves on.
        """
        if self.external:
            now = time.perf_counter_ns()
            period_ns = now - self.last_wake_ns
            self.last_wake_ns = now
            return period_ns / 1e9, period_ns - self.period_ns > self.late_ns
        self.deadline_ns += self.period_ns
        remaining = self.deadline_ns - time.perf_counter_ns() - self.spin_ns
        if remaining > 0:
            time.sleep(remaining / 1e9)
        warm_ns = self.deadline_ns - self.warm_lead_ns
        if warm is not None and time.perf_counter_ns() < warm_ns:  # not when the sleep overshot: the tick is due
            while time.perf_counter_ns() < warm_ns:
                pass
            warm()
        while time.perf_counter_ns() < self.deadline_ns:
            pass
        now = time.perf_counter_ns()
        late = now - self.deadline_ns > self.late_ns
        if now - self.deadline_ns > self.period_ns:
            self.deadline_ns = now
        period_s = (now - self.last_wake_ns) / 1e9
        self.last_wake_ns = now
        return period_s, late

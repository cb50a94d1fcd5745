"""Pacing at absolute deadlines and the loop's timing statistics.

Sleep most of each period, spin the last ``spin_s`` to the deadline: a busy spin under
SCHED_FIFO would starve a 2-core machine. Real-time privileges (core pinning, SCHED_FIFO,
mlockall) are requested when asked and reported as granted or not.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import time

import numpy as np

__all__ = ["Pacer", "TimingStats", "request_realtime"]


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


class TimingStats:
    """Period jitter, lateness and tick cost of a run, kept in preallocated arrays.

    A tick's cost is broken down into its compiled part (``kernel``), and apart from it the
    worker's Python between ticks (``between``) and its journal flushes (``flush``, counted
    only on the ticks that flushed).
    """

    def __init__(self, period_s: float, capacity: int = 4_000_000):
        self.period_s = period_s
        self._jitter_us = np.empty(capacity, dtype=np.float32)
        self._cost_us = np.empty(capacity, dtype=np.float32)
        self._kernel_us = np.empty(capacity, dtype=np.float32)
        self._between_us = np.empty(capacity, dtype=np.float32)
        self._flush_us = np.empty(capacity // 10, dtype=np.float32)
        self.count = 0
        self.flushes = 0
        self.late_ticks = 0

    def add(self, period_s: float, cost_s: float, late: bool, kernel_s: float = 0.0, between_s: float = 0.0, flush_s: float = 0.0) -> None:
        i = self.count
        if i < self._jitter_us.size:
            self._jitter_us[i] = (period_s - self.period_s) * 1e6
            self._cost_us[i] = cost_s * 1e6
            self._kernel_us[i] = kernel_s * 1e6
            self._between_us[i] = between_s * 1e6
            self.count = i + 1
        if flush_s and self.flushes < self._flush_us.size:
            self._flush_us[self.flushes] = flush_s * 1e6
            self.flushes += 1
        self.late_ticks += late

    def summary(self) -> dict:
        """``period_jitter_us`` (|period - nominal|: p50, p99, max), late ticks, ``tick_cost_us``
        and its ``breakdown_us`` (kernel, between, flush: p50, p99, max)."""
        n = self.count
        if n == 0:
            return {"ticks": 0, "late_ticks": 0, "period_jitter_us": None, "tick_cost_us": None}
        return {
            "ticks": n,
            "late_ticks": int(self.late_ticks),
            "period_jitter_us": _percentiles(np.abs(self._jitter_us[:n])),
            "tick_cost_us": {k: v for k, v in _percentiles(self._cost_us[:n]).items() if k != "max"},
            "breakdown_us": {
                "kernel": _percentiles(self._kernel_us[:n]),
                "between": _percentiles(self._between_us[:n]),
                "flush": _percentiles(self._flush_us[: self.flushes]) if self.flushes else None,
            },
        }


def _percentiles(values_us: np.ndarray) -> dict[str, float]:
    return {
        "p50": float(np.percentile(values_us, 50)),
        "p99": float(np.percentile(values_us, 99)),
        "max": float(values_us.max()),
    }


class Pacer:
    """Absolute deadlines every ``period_s``: sleep, then spin the last ``spin_s``.

    With ``external`` the bench paces the loop (an I/O target whose frames arrive at its own
    1 kHz, waited for in ``read``): the pacer does not sleep, it only measures.
    """

    def __init__(self, period_s: float, spin_s: float = 150e-6, late_s: float = 0.0005, external: bool = False):
        self.external = external
        self.period_ns = round(period_s * 1e9)
        self.spin_ns = round(spin_s * 1e9)
        self.late_ns = round(late_s * 1e9)
        self.deadline_ns = time.perf_counter_ns()
        self.last_wake_ns = self.deadline_ns

    def restart(self) -> None:
        """Make the next deadline one period from now."""
        self.deadline_ns = time.perf_counter_ns()
        self.last_wake_ns = self.deadline_ns

    def wait(self) -> tuple[float, bool]:
        """Sleep to the next deadline; return the measured period (s) and whether it was late.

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
        while time.perf_counter_ns() < self.deadline_ns:
            pass
        now = time.perf_counter_ns()
        late = now - self.deadline_ns > self.late_ns
        if now - self.deadline_ns > self.period_ns:
            self.deadline_ns = now
        period_s = (now - self.last_wake_ns) / 1e9
        self.last_wake_ns = now
        return period_s, late

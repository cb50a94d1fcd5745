"""Heavy request work (sampling a profile, predicting a run) on a few low-priority threads.

A viewer may ask for an hour-long prediction or a 100 000-point profile's samples at any
time; that work must never take the CPU from the real-time worker, which on a 2-core host
it would (the worker then trips on late ticks). It runs here, on at most ``HEAVY_THREADS``
threads at nice 19, so the worker and the server's own threads always come first; what
holds the GIL meanwhile cannot silence the heartbeats either (they come from a process of
their own, see :mod:`loadsim.runtime.heartbeat`).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

__all__ = ["HEAVY_NICE", "HEAVY_THREADS", "heavy"]

HEAVY_THREADS = 2
HEAVY_NICE = 19

T = TypeVar("T")


def _lower_priority() -> None:
    """This thread (Linux schedules threads one by one) at the lowest priority."""
    os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), HEAVY_NICE)


_POOL = ThreadPoolExecutor(max_workers=HEAVY_THREADS, thread_name_prefix="heavy", initializer=_lower_priority)


def heavy(fn: Callable[..., T], *args) -> T:
    """``fn(*args)`` on a low-priority thread; its result, or its exception, here."""
    return _POOL.submit(fn, *args).result()

"""The paced loop around a worker: wait for the deadline, tick, handle commands, time it."""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable

from loadsim.runtime.timing import Pacer
from loadsim.runtime.worker import Worker

__all__ = ["run_paced"]


def run_paced(
    worker: Worker,
    should_stop: Callable[[], bool],
    between_ticks: Callable[[], None] | None = None,
    pacer: Pacer | None = None,
) -> None:
    """Tick ``worker`` every period until ``should_stop()``; ``between_ticks`` handles commands.

    An exception in a tick makes the bench safe and ends the run as failed; the loop goes
    on in the safe state, so the worker still answers.
    """
    external = bool(getattr(worker.io, "self_paced", False))
    pacer = pacer or Pacer(worker.period_s, late_s=worker.bench.interlocks.late_tick_s, external=external)
    pacer.restart()
    while not should_stop():
        period_s, late = pacer.wait()
        start_ns = time.perf_counter_ns()
        try:
            worker.tick(late)
        except Exception:
            worker.fail(traceback.format_exc(limit=3).strip().splitlines()[-1])
        cost_s = (time.perf_counter_ns() - start_ns) / 1e9
        if worker.run is not None:
            worker.timing.add(period_s, cost_s, late)
        if between_ticks is not None:
            between_ticks()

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

    A tick's cost is its deadline work (:meth:`Worker.control_tick`: read to record); the
    worker's own work between ticks (:meth:`Worker.after_tick`) and its journal flushes are
    timed apart.

    An exception in a tick makes the bench safe and ends the run as failed; the loop goes
    on in the safe state, so the worker still answers. A run started between ticks has its
    first period from the start's end, as one started before the loop does: the start (some
    2 ms) is not counted as the run's first tick, late.
    """
    external = bool(getattr(worker.io, "self_paced", False))
    pacer = pacer or Pacer(worker.period_s, late_s=worker.bench.interlocks.late_tick_s, external=external)
    pacer.restart()
    clock = time.perf_counter_ns
    while not should_stop():
        period_s, late = pacer.wait(worker.rehearse)
        start_ns = clock()
        try:
            worker.control_tick(late)
            written_ns = clock()
            flush_s = worker.after_tick()
            done_ns = clock()
        except Exception:
            worker.fail(traceback.format_exc(limit=3).strip().splitlines()[-1])
        else:
            if worker.run is not None:
                worker.timing.add(
                    period_s, (written_ns - start_ns) / 1e9, late, worker.kernel_ns / 1e9, (done_ns - written_ns) / 1e9 - flush_s, flush_s
                )
        if between_ticks is not None:
            run = worker.run
            between_ticks()
            if worker.run is not None and worker.run is not run:
                pacer.restart()

"""Where campaign tasks run: a Dask client on an existing scheduler, or on a local cluster of
worker processes (one thread each, the scheduler in this process) that :func:`connect` starts,
and the loop that runs batches on either, retrying a batch once when it fails and again when it
is lost with a worker that died (a local cluster's nanny starts a new worker in its place).

Every worker is warmed up as it joins (the compiled prediction loaded, not compiled per task)
and, when asked, lowered to a nice value first, so a local cluster never competes with the
console's 1 kHz worker for a core.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from distributed.diagnostics.plugin import WorkerPlugin

from loadsim.errors import ConfigError

__all__ = ["SCHEDULER_ENV", "DaskCluster", "LowPriority", "StopReason", "WarmUp", "batches", "connect", "run_batches"]

log = logging.getLogger(__name__)

#: An existing Dask scheduler's address (``tcp://HOST:PORT``), used when none is given.
SCHEDULER_ENV = "LOADSIM_DASK_SCHEDULER"
#: How often the collecting loop looks at the cancel callback, the deadline and the process cap.
_POLL_S = 0.05
#: A batch lost with a dying worker (not failed by its own code) runs again up to this many times.
MAX_LOST = 3
_CONNECT_TIMEOUT_S = 10.0
#: A batch holds this share of the items not yet batched, per worker thread: large batches first
#: (little overhead), ever smaller ones towards the end (no worker idles long while the last run).
#: Fixed batches of a quarter of a thread's share let one worker idle for up to a batch at the end:
#: with measured sample times that alone bounds 1 -> 2 worker scaling at 1.70x; this plan, 1.98x.
_GUIDED_SHARE = 0.25
#: A local cluster's workers: no statistical profiler (a thread taking the GIL every 10 ms beside every task).
_LOCAL_WORKER_CONFIG = {"distributed.worker.profile.enabled": False}

StopReason = Literal["done", "cancelled", "budget"]


class LowPriority(WorkerPlugin):
    """Lowers every thread of a worker process to ``nice`` as it joins (threads it starts later inherit it)."""

    name = "loadsim-low-priority"

    def __init__(self, nice: int):
        self.nice = nice

    def setup(self, worker) -> None:
        for tid in os.listdir("/proc/self/task"):  # Linux sets the priority of one thread at a time
            try:
                os.setpriority(os.PRIO_PROCESS, int(tid), self.nice)
            except (OSError, ValueError):  # a thread that has just ended
                pass


class WarmUp(WorkerPlugin):
    """Warms each worker once, as it joins (numba's cache loaded, not recompiled per task)."""

    name = "loadsim-warm-up"

    def setup(self, worker) -> None:
        from loadsim.campaigns.execute import warm_up

        seconds = warm_up()
        log.info("worker %s warmed up in %.2f s", worker.address, seconds)


@dataclass
class DaskCluster:
    """A Dask client and its scheduler's address; for a local cluster, the cluster itself, its
    full size in worker processes and the size it is scaled to now; ``start_s`` (the cluster
    started and its workers warmed) and ``warm_up_s`` (of that, the workers' warm-up)."""

    client: Any
    local: Any = None
    processes: int = 0
    start_s: float = 0.0
    warm_up_s: float = 0.0
    address: str = field(init=False)
    size: int = field(init=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def __post_init__(self):
        self.address, self.size = self.client.scheduler.address, self.processes

    def threads(self) -> int:
        """Worker threads the scheduler has now."""
        return sum(self.client.nthreads().values())

    def cap(self, processes: int | None) -> None:
        """A local cluster scaled to at most ``processes`` worker processes (None: its full size again)."""
        if self.local is None:
            return
        wanted = self.processes if processes is None else max(1, min(self.processes, processes))
        with self._lock:
            if wanted != self.size:
                log.info("the local Dask cluster goes from %d to %d worker processes", self.size, wanted)
                self.local.scale(wanted)
                self.size = wanted

    def close(self) -> None:
        self.client.close()
        if self.local is not None:
            self.local.close()


def connect(scheduler: str | None = None, workers: int | None = None, nice: int = 0) -> DaskCluster:
    """A client on ``scheduler`` (or $LOADSIM_DASK_SCHEDULER), else on a new local cluster of
    ``workers`` processes (default: one per core) at ``nice``; every worker warmed as it joins."""
    import dask
    from distributed import Client, LocalCluster

    start = time.perf_counter()
    scheduler = scheduler or os.environ.get(SCHEDULER_ENV) or None
    if scheduler is not None:
        if workers is not None:
            raise ConfigError("--workers sizes the local cluster; an existing scheduler has its own workers")
        try:
            cluster = DaskCluster(Client(scheduler, timeout=_CONNECT_TIMEOUT_S))
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    else:
        if workers is not None and workers < 1:
            raise ConfigError(f"--workers {workers}: must be at least 1")
        count = workers if workers is not None else os.cpu_count() or 1
        with dask.config.set(_LOCAL_WORKER_CONFIG):  # each nanny passes the configuration on to its worker
            local = LocalCluster(n_workers=count, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=logging.ERROR)
        cluster = DaskCluster(Client(local), local, count)
    try:
        warm_start = time.perf_counter()
        if nice:
            cluster.client.register_plugin(LowPriority(nice), name=LowPriority.name)
        cluster.client.register_plugin(WarmUp(), name=WarmUp.name)
        cluster.warm_up_s = time.perf_counter() - warm_start
    except BaseException:
        cluster.close()
        raise
    cluster.start_s = time.perf_counter() - start
    return cluster


def batches(total: int, threads: int, max_size: int, size: int | None = None) -> list[list[int]]:
    """Indices 0 .. total-1 in batches: of ``size`` each when given, else guided (each batch
    ``_GUIDED_SHARE / threads`` of what is left, at most ``max_size``, at least 1)."""
    made: list[list[int]] = []
    start = 0
    while start < total:
        step = size or max(1, min(max_size, math.ceil((total - start) * _GUIDED_SHARE / max(1, threads))))
        made.append(list(range(start, min(start + step, total))))
        start += step
    return made


def run_batches(
    cluster: DaskCluster,
    task: Callable[[Any, list[int]], list],
    shared: Any,
    batches: Sequence[list[int]],
    done: Callable[[list[int], list], None],
    failed: Callable[[list[int], str], list],
    *,
    cancelled: Callable[[], bool] | None = None,
    deadline: float | None = None,
    processes: Callable[[], int | None] | None = None,
) -> StopReason:
    """Run ``task(shared, batch)`` for every batch on the cluster (``shared`` sent to every worker
    once) and pass each batch's outputs to ``done(batch, outputs)`` as it finishes.

    A batch whose task raised twice, or that was lost with a worker more than MAX_LOST times,
    gives ``failed(batch, reason)`` as its outputs. ``cancelled()`` is asked, the ``deadline``
    (a ``time.perf_counter()`` value) looked at and ``processes()`` (a cap on a local cluster's
    processes, None: no cap) applied every poll; a cancel or the deadline drops the batches not
    yet finished. What stopped it: done, cancelled or budget.
    """
    from distributed import as_completed

    client = cluster.client
    scattered = client.scatter(shared, broadcast=True, hash=False)
    run_id = uuid.uuid4().hex[:8]
    futures = {
        client.submit(task, scattered, batch, retries=1, pure=False, key=f"loadsim-{run_id}-{i}"): batch for i, batch in enumerate(batches)
    }
    finished = as_completed(futures)
    lost: dict[str, int] = {}  # key -> times its batch was lost with a worker
    stopped: StopReason = "done"
    try:
        while not finished.is_empty():
            if processes is not None:
                cluster.cap(processes())
            if cancelled is not None and cancelled():
                stopped = "cancelled"
            elif deadline is not None and time.perf_counter() > deadline:
                stopped = "budget"
            if stopped != "done":
                break
            if not finished.has_ready():
                time.sleep(_POLL_S)
                continue
            for future in finished.next_batch(block=False):
                batch = futures[future]
                if future.status == "finished":
                    outputs = future.result()
                elif future.status == "error":
                    exc = future.exception()
                    log.warning("batch %s failed twice", future.key, exc_info=exc)
                    outputs = failed(batch, f"task failed twice: {type(exc).__name__}: {exc}")
                elif (tries := lost.get(future.key, 0) + 1) <= MAX_LOST:
                    # Lost with a worker that died (its result, or its run): not failed by it, so it runs again.
                    again = client.submit(task, scattered, batch, retries=1, pure=False, key=f"{future.key}-again")
                    futures[again], lost[again.key] = batch, tries
                    finished.add(again)
                    continue
                else:
                    outputs = failed(batch, f"lost with a worker {MAX_LOST + 1} times")
                done(batch, outputs)
    finally:
        client.cancel([f for f in futures if not f.done()])
    return stopped

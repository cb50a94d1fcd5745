"""The console's Dask cluster for campaigns and tolerance checks.

Without a ``dask_scheduler`` setting it is a local cluster of worker processes at nice 19
(``campaign_workers`` of them, default one per core), kept between jobs: the first job starts it,
later ones reuse it, and it closes ``campaign_cluster_idle_s`` after the last job using it ended,
or when the server stops. A worker that dies is replaced by its nanny (the batches it held run
again, :func:`loadsim.campaigns.cluster.run_batches`). With the setting, each job connects to that
scheduler and disconnects after.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import TYPE_CHECKING

from loadsim.server.settings import Settings

if TYPE_CHECKING:  # Dask is imported only when a job runs on it
    from loadsim.campaigns.cluster import DaskCluster

__all__ = ["CLUSTER_NICE", "ClusterUse", "ConsoleCluster"]

log = logging.getLogger(__name__)

#: The nice value of the local cluster's worker processes.
CLUSTER_NICE = 19


@dataclass(frozen=True)
class ClusterUse:
    """What a job got: the cluster, whether it was already up, and the start it paid (0 when reused)."""

    cluster: DaskCluster
    reused: bool
    start_s: float

    def describe(self) -> dict:
        return {"scheduler": self.cluster.address, "reused": self.reused, "start_s": self.start_s}


class ConsoleCluster:
    """Starts, lends, and closes the console's Dask cluster (see the module's docstring)."""

    def __init__(self, settings: Settings):
        self._scheduler, self._workers, self.idle_s = settings.dask_scheduler, settings.campaign_workers, settings.campaign_cluster_idle_s
        self._lock = threading.Lock()
        self._cluster: DaskCluster | None = None
        self._started_at: datetime | None = None
        self._users = 0
        self._jobs = 0  # jobs served by the cluster now up
        self._idle_since: float | None = None
        self._timer: threading.Timer | None = None
        self._closed = False

    @property
    def local(self) -> bool:
        return self._scheduler is None

    @contextlib.contextmanager
    def use(self) -> Iterator[ClusterUse]:
        """The cluster for one job: the local one (started if it is not up) or a connection to the scheduler."""
        from loadsim.campaigns.cluster import connect

        if not self.local:
            cluster = connect(self._scheduler)
            try:
                yield ClusterUse(cluster, False, cluster.start_s)
            finally:
                cluster.close()
            return
        with self._lock:
            if self._closed:
                raise RuntimeError("the server is stopping")
            reused = self._cluster is not None
            if not reused:
                self._cluster = connect(None, self._workers, nice=CLUSTER_NICE)
                self._started_at, self._jobs = datetime.now(UTC), 0
                log.info("local Dask cluster of %d processes started in %.1f s at %s", self._cluster.processes, self._cluster.start_s,
                         self._cluster.address)  # fmt: skip
            cluster = self._cluster
            self._users += 1
            self._jobs += 1
            self._idle_since = None
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None
        try:
            yield ClusterUse(cluster, reused, 0.0 if reused else cluster.start_s)
        finally:
            with self._lock:
                self._users -= 1
                if self._users == 0 and not self._closed:
                    self._idle_since = time.monotonic()
                    self._timer = threading.Timer(self.idle_s, self._close_if_idle)
                    self._timer.daemon = True
                    self._timer.start()

    def status(self) -> dict:
        """Whether the local cluster is up, where, since when, its size and how many jobs use it."""
        with self._lock:
            cluster = self._cluster
            return {
                "kind": "local" if self.local else "external",
                "running": cluster is not None,
                "scheduler": cluster.address if cluster is not None else self._scheduler,
                "processes": cluster.size if cluster is not None else 0,
                "started_at": self._started_at if cluster is not None else None,
                "start_s": cluster.start_s if cluster is not None else None,
                "jobs_served": self._jobs if cluster is not None else 0,
                "in_use": self._users,
                "idle_s": None if self._idle_since is None else time.monotonic() - self._idle_since,
                "idle_timeout_s": self.idle_s,
            }

    def _close_if_idle(self) -> None:
        with self._lock:
            if self._users or self._idle_since is None or time.monotonic() - self._idle_since < self.idle_s - 0.01:
                return
            log.info("local Dask cluster idle for %.0f s: closing it", self.idle_s)
            self._close()

    def _close(self) -> None:
        """Close the local cluster; call with the lock held."""
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if self._cluster is not None:
            cluster, self._cluster, self._idle_since = self._cluster, None, None
            try:
                cluster.close()
            except Exception:  # closing must not fail the server's stop
                log.exception("closing the local Dask cluster")

    def close(self) -> None:
        """The server stops (after its jobs): the local cluster closes and no job may start another."""
        with self._lock:
            self._closed = True
            self._close()

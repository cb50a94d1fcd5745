"""Background jobs: work that takes seconds to hours (identification fits, drive iterations,
campaigns) run off the request threads and off the loop, each with a lifecycle, progress, a
result or a failure, and a cancel.

A job is a function ``work(job: JobContext) -> dict``; it reports progress with
``job.progress(fraction, message)``, which also raises :class:`JobCancelled` once a cancel was
asked, so a cancel takes effect at the job's next progress report. A job that needs both cores
(``heavy``) is refused while the bench is armed or running, since it would starve the loop.
"""

from __future__ import annotations

import logging
import threading
import uuid
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import UTC, datetime

from loadsim.errors import ConfigError
from loadsim.lifecycle import Lifecycle
from loadsim.server.errors import Conflict, Forbidden, NotFound

__all__ = ["JOBS", "Job", "JobCancelled", "JobContext", "JobService", "LIVE_JOB_STATES"]

log = logging.getLogger(__name__)

#: The job lifecycle.
JOBS = Lifecycle(
    "job",
    {
        ("queued", "start"): "running",
        ("queued", "cancel"): "cancelled",
        ("running", "cancel"): "cancelling",
        ("running", "finish"): "done",
        ("running", "fail"): "failed",
        ("cancelling", "finish"): "done",  # it ended before its next progress report
        ("cancelling", "fail"): "failed",
        ("cancelling", "cancelled"): "cancelled",
    },
)
LIVE_JOB_STATES = JOBS.live
#: Bench states in which a heavy job is refused.
BUSY_BENCH_STATES = frozenset({"armed", "running", "unloading"})
#: Finished jobs kept for reading back (the oldest are forgotten first).
KEEP_FINISHED = 200


class JobCancelled(Exception):
    """Raised inside a job at its next progress report after a cancel."""


def _now() -> datetime:
    return datetime.now(UTC)


@dataclass
class Job:
    """One job as the service keeps it; read with :meth:`JobService.get`."""

    id: str
    kind: str
    title: str
    owner_id: int
    owner: str
    heavy: bool
    state: str = "queued"
    progress: float = 0.0
    message: str = ""
    result: dict | None = None
    error: str | None = None
    created_at: datetime = field(default_factory=_now)
    started_at: datetime | None = None
    ended_at: datetime | None = None

    def describe(self) -> dict:
        """What the stream and the API show of it."""
        return {
            "id": self.id, "kind": self.kind, "title": self.title, "owner": self.owner, "state": self.state,
            "progress": self.progress, "message": self.message, "heavy": self.heavy,
        }  # fmt: skip


class JobContext:
    """What a job's work function sees of its job."""

    def __init__(self, service: JobService, job: Job):
        self._service, self._job = service, job

    def progress(self, fraction: float, message: str = "") -> None:
        """Report progress (0..1); raises JobCancelled if a cancel was asked."""
        self._service._progress(self._job, fraction, message)

    @property
    def cancel_asked(self) -> bool:
        """Whether a cancel was asked (for work that stops on its own terms rather than at a progress report)."""
        return self._job.state == "cancelling"


class JobService:
    """Starts, follows and cancels background jobs; ``bench_state()`` tells whether the bench is busy."""

    def __init__(self, bench_state: Callable[[], str], workers: int = 2):
        self._bench_state = bench_state
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="job")
        self._lock = threading.Lock()
        self._jobs: OrderedDict[str, Job] = OrderedDict()

    def busy_bench(self) -> str | None:
        """The bench's state when it is armed or running (a heavy job waits), else None."""
        bench = self._bench_state()
        return bench if bench in BUSY_BENCH_STATES else None

    def submit(self, kind: str, title: str, work: Callable[[JobContext], dict], owner_id: int, owner: str, heavy: bool = False) -> Job:
        """Queue ``work``; Conflict if it is heavy and the bench is armed or running."""
        if heavy and (bench := self.busy_bench()) is not None:
            raise Conflict(f"the bench is {bench}: a {kind} job needs both cores and waits until the bench is idle")
        job = Job(uuid.uuid4().hex, kind, title[:200], owner_id, owner, heavy)
        with self._lock:
            self._jobs[job.id] = job
            self._forget_old()
        self._pool.submit(self._run, job, work)
        log.info("job %s (%s) queued by %s: %s", job.id, kind, owner, job.title)
        return job

    def get(self, job_id: str) -> Job:
        with self._lock:
            job = self._jobs.get(job_id)
        if job is None:
            raise NotFound(f"no job {job_id}")
        return job

    def list(self) -> list[Job]:
        """Every job kept, newest first."""
        with self._lock:
            return list(reversed(self._jobs.values()))

    def live(self) -> list[dict]:
        """The jobs not yet ended, for the stream."""
        with self._lock:
            return [job.describe() for job in self._jobs.values() if job.state in LIVE_JOB_STATES]

    def cancel(self, job_id: str, user_id: int, admin: bool = False) -> Job:
        """Ask a job to stop (its owner or an admin); Conflict once it has ended."""
        job = self.get(job_id)
        if job.owner_id != user_id and not admin:
            raise Forbidden(f"job {job_id} is {job.owner}'s: only its owner or an admin may cancel it")
        with self._lock:
            self._change(job, "cancel")
            if job.state == "cancelled":
                job.ended_at = _now()
        log.info("job %s: cancel asked", job.id)
        return job

    def shutdown(self) -> None:
        """The server stops: live jobs are cancelled at their next progress report; waits for them."""
        with self._lock:
            for job in self._jobs.values():
                if job.state in ("queued", "running"):
                    self._change(job, "cancel")
        self._pool.shutdown(wait=True, cancel_futures=True)

    # --- the job's own thread --------------------------------------------------------

    def _change(self, job: Job, event: str) -> None:
        """Apply a transition; call with the lock held. TransitionError (a ValueError) if refused."""
        try:
            job.state = JOBS.next(job.state, event)
        except ValueError as exc:
            raise Conflict(str(exc)) from None

    def _progress(self, job: Job, fraction: float, message: str) -> None:
        with self._lock:
            if job.state == "cancelling":
                raise JobCancelled
            job.progress = min(1.0, max(0.0, float(fraction)))
            job.message = message[:500]

    def _run(self, job: Job, work: Callable[[JobContext], dict]) -> None:
        with self._lock:
            if job.state != "queued":  # cancelled while queued
                return
            self._change(job, "start")
            job.started_at = _now()
        try:
            result = work(JobContext(self, job))
        except JobCancelled:
            with self._lock:
                self._change(job, "cancelled")
                job.ended_at = _now()
            log.info("job %s cancelled", job.id)
            return
        except Exception as exc:
            if isinstance(exc, ConfigError):  # the data cannot answer: the user's message, no traceback
                log.warning("job %s (%s) failed: %s", job.id, job.kind, exc)
            else:
                log.exception("job %s (%s) failed", job.id, job.kind)
            with self._lock:
                self._change(job, "fail")
                job.error = str(exc) or type(exc).__name__
                job.ended_at = _now()
            return
        with self._lock:
            self._change(job, "finish")
            job.result, job.progress, job.ended_at = result, 1.0, _now()
        log.info("job %s (%s) done", job.id, job.kind)

    def _forget_old(self) -> None:
        finished = [jid for jid, j in self._jobs.items() if j.state not in LIVE_JOB_STATES]
        for jid in finished[: max(0, len(finished) - KEEP_FINISHED)]:
            del self._jobs[jid]

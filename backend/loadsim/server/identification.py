"""Identification jobs: bench parameters fitted to stored runs, as background jobs."""

from __future__ import annotations

from collections.abc import Callable

from sqlalchemy.orm import sessionmaker

from loadsim.analysis.identify import identify_friction
from loadsim.analysis.records import Record
from loadsim.physics.bench import BenchConfig
from loadsim.server.errors import Conflict, NotFound
from loadsim.server.jobs import JobContext
from loadsim.server.lifecycles import RUNS
from loadsim.storage.models import Run
from loadsim.storage.traces import load_samples

__all__ = ["friction_work"]


def friction_work(sessions: sessionmaker, run_id: str) -> Callable[[JobContext], dict]:
    """The work of fitting the load piston's viscous friction to run ``run_id`` (thesis 3.2), with the
    bench configuration the run was recorded with; NotFound or Conflict at once if it cannot start."""
    with sessions() as session:
        run = session.get(Run, run_id)
        if run is None:
            raise NotFound(f"no run {run_id}")
        if not RUNS.final(run.state):
            raise Conflict(f"run {run_id} is {run.state}: identify from a run that has ended")
        bench = BenchConfig.model_validate(run.bench_snapshot)
        period_s = run.period_s
        engine = session.get_bind()

    def work(job: JobContext) -> dict:
        job.progress(0.1, "reading the run's samples")
        _, rows = load_samples(engine, run_id)
        job.progress(0.6, f"fitting the friction to {len(rows)} samples")
        result = identify_friction(Record(period_s, rows), bench)
        return {"run_id": run_id, **result}

    return work

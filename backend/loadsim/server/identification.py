"""Identification jobs: bench parameters fitted to stored runs, as background jobs."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from sqlalchemy.orm import sessionmaker

from loadsim.analysis.estimate import FitRecord, estimate, parse_fit_keys
from loadsim.analysis.identify import identify_friction
from loadsim.analysis.records import Record
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig, ControllerDefaults
from loadsim.server.errors import Conflict, Invalid, NotFound
from loadsim.server.jobs import JobContext
from loadsim.server.lifecycles import RUNS
from loadsim.storage.models import Run
from loadsim.storage.traces import load_samples

__all__ = ["fit_work", "friction_work"]

#: Share of a fit job's progress spent reading the runs; the iterations share the rest.
_READ_SHARE = 0.1


def _ended_run(session, run_id: str) -> Run:
    run = session.get(Run, run_id)
    if run is None:
        raise NotFound(f"no run {run_id}")
    if not RUNS.final(run.state):
        raise Conflict(f"run {run_id} is {run.state}: identify from a run that has ended")
    return run


def _record(engine, run_id: str, period_s: float) -> Record:
    ticks, rows = load_samples(engine, run_id)
    return Record(period_s, rows, first_tick=int(ticks[0]) if ticks.size else 0, meta={"run_id": run_id})


def friction_work(sessions: sessionmaker, run_id: str) -> Callable[[JobContext], dict]:
    """The work of fitting the load piston's viscous friction to run ``run_id`` (thesis 3.2), with the
    bench configuration the run was recorded with; NotFound or Conflict at once if it cannot start."""
    with sessions() as session:
        run = _ended_run(session, run_id)
        bench = BenchConfig.model_validate(run.bench_snapshot)
        period_s = run.period_s
        engine = session.get_bind()

    def work(job: JobContext) -> dict:
        job.progress(0.1, "reading the run's samples")
        record = _record(engine, run_id, period_s)
        job.progress(0.6, f"fitting the friction to {len(record)} samples")
        result = identify_friction(record, bench)
        return {"run_id": run_id, **result}

    return work


def fit_work(
    sessions: sessionmaker, run_ids: Sequence[str], keys: Sequence[str], rest_run_id: str | None = None, max_iterations: int = 40
) -> Callable[[JobContext], dict]:
    """The work of fitting bench ``keys`` to ended runs by replaying each with the controller it ran
    with, starting from the bench the first run was recorded on (a rest run, if given, sets the noise
    levels). NotFound, Conflict or Invalid (``loc`` in the request body) at once if it cannot start."""
    if not run_ids:
        raise Invalid(["body", "run_ids"], "give at least one run")
    if len(set(run_ids)) < len(run_ids):
        raise Invalid(["body", "run_ids"], "a run is given twice")
    with sessions() as session:
        runs = [_ended_run(session, run_id) for run_id in run_ids]
        rest = _ended_run(session, rest_run_id) if rest_run_id is not None else None
        bench = BenchConfig.model_validate(runs[0].bench_snapshot)
        try:
            keys = parse_fit_keys(list(keys), bench)
        except ConfigError as exc:
            raise Invalid(["body", "fit"], str(exc).removeprefix("fit: ")) from None
        described = [
            (run.id, run.period_s, run.profile_snapshot.get("mode") == "open_loop", ControllerDefaults.model_validate(run.controller),
             BenchConfig.model_validate(run.bench_snapshot))
            for run in runs
        ]  # fmt: skip
        rest_period_s = rest.period_s if rest is not None else None
        engine = session.get_bind()

    def work(job: JobContext) -> dict:
        items = []
        for i, (run_id, period_s, open_loop, controller, recorded_on) in enumerate(described):
            job.progress(_READ_SHARE * i / len(described), f"reading run {run_id[:8]}")
            items.append(FitRecord(_record(engine, run_id, period_s), f"run {run_id}", open_loop, controller, recorded_on))
        rest_record = _record(engine, rest_run_id, rest_period_s) if rest_run_id is not None else None
        job.progress(_READ_SHARE, f"fitting {', '.join(keys)}")

        def iteration(number: int, cost: float) -> None:
            share = _READ_SHARE + (1 - _READ_SHARE) * min(number / max_iterations, 1.0)
            job.progress(share, f"iteration {number} of at most {max_iterations}: cost {cost:.6g}")

        return estimate(bench, items, keys, rest=rest_record, max_iterations=max_iterations, progress=iteration)

    return work

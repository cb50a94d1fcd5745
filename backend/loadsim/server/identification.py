"""Identification jobs: bench parameters fitted to stored runs, as background jobs."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from sqlalchemy.orm import sessionmaker

from loadsim.analysis.estimate import FitRecord, bench_with, estimate, parse_fit_keys
from loadsim.analysis.identify import identify_friction
from loadsim.analysis.records import Record
from loadsim.analysis.validation import validate
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig, ControllerDefaults
from loadsim.reports import render_page, validation_sections
from loadsim.server import audit, bench_versions
from loadsim.server.design import linear_figures
from loadsim.server.errors import Conflict, Invalid, NotFound
from loadsim.server.jobs import Job, JobContext, JobService
from loadsim.server.lifecycles import RUNS
from loadsim.storage.models import Run, User
from loadsim.storage.traces import load_samples

__all__ = ["accept_fit", "fit_work", "friction_work", "validation_report"]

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

        result = estimate(bench, items, keys, rest=rest_record, max_iterations=max_iterations, progress=iteration)
        return {**result, "run_ids": list(run_ids), "rest_run_id": rest_run_id}

    return work


def _fit(jobs: JobService, job_id: str) -> Job:
    job = jobs.get(job_id)
    if job.kind != "identify":
        raise Conflict(f"job {job_id} is {job.kind}, not a fit of bench parameters")
    if job.state != "done":
        raise Conflict(f"job {job_id} is {job.state}: only a finished fit has a result")
    return job


def _identified(session, bench_id: int, job: Job) -> tuple:
    """(the version in force, its bench, that bench with the fitted values)."""
    latest = bench_versions.latest_version(session, bench_id)
    parameters = job.result["parameters"]
    try:
        identified = bench_with(latest.config, list(parameters), [p["value"] for p in parameters.values()])
    except ConfigError as exc:
        raise Conflict(str(exc)) from None
    return latest, BenchConfig.model_validate(latest.config), identified


def accept_fit(session, jobs: JobService, bench_id: int, user: User, job_id: str, comment: str, remote_addr: str) -> dict:
    """An admin accepts a finished fit: the bench's next configuration version is the one in force
    with the fitted values, stored with its provenance (job, runs, estimates, residuals, the diff
    against the version it came from); the design figures before and after (the controller's
    designed gains follow the new plant)."""
    job = _fit(jobs, job_id)
    latest, before, identified = _identified(session, bench_id, job)
    diff = {}
    for key, estimate_ in job.result["parameters"].items():
        section, name = key.split(".")
        diff[key] = {"before": getattr(getattr(before, section), name), "after": estimate_["value"], "ci95": estimate_["ci95"]}
    provenance = {
        "job_id": job.id,
        "run_ids": job.result["run_ids"],
        "rest_run_id": job.result["rest_run_id"],
        "from_version": latest.version,
        "diff": diff,
        "correlations": job.result["correlations"],
        "residual_rms": job.result["residual_rms"],
        "warnings": job.result["warnings"],
    }
    row = bench_versions.add_version(session, bench_id, identified, comment or f"identified by job {job.id}", user.id)
    row.provenance = provenance
    audit.record(session, user, "bench_config_version", str(row.version), remote_addr, job_id=job.id, from_version=latest.version)
    session.commit()
    return {
        "id": row.id,
        "version": row.version,
        "provenance": provenance,
        "figures_before": linear_figures(before),
        "figures_after": linear_figures(identified),
    }


def validation_report(session, jobs: JobService, bench_id: int, job_id: str, run_ids: list[str]) -> tuple[str, str, bool]:
    """The model-validation report of a finished fit on ended runs it did not use (each replayed
    open or closed loop as it ran) through the version in force with the fitted values: its file
    name, its page, and whether every check passed."""
    job = _fit(jobs, job_id)
    if not run_ids:
        raise Invalid(["query", "run_id"], "give at least one run to validate on")
    used = set(job.result["run_ids"]) & set(run_ids)
    if used:
        raise Invalid(["query", "run_id"], f"run {sorted(used)[0]} was fitted: validate on runs the fit did not use")
    _latest, _before, identified = _identified(session, bench_id, job)
    runs = [_ended_run(session, run_id) for run_id in run_ids]
    engine = session.get_bind()
    validations = [
        validate(identified, _record(engine, run.id, run.period_s), f"run {run.id[:8]} ({run.profile_name})",
                 "open" if run.profile_snapshot.get("mode") == "open_loop" else "closed")
        for run in runs
    ]  # fmt: skip
    passed = all(v.passed for v in validations)
    title = f"Model validation of job {job.id[:8]}: {'PASS' if passed else 'FAIL'}"
    return f"validation-{job.id[:8]}.html", render_page(title, validation_sections(identified, validations)), passed

"""A stored run's metadata for file headers: flat text and numbers."""

from __future__ import annotations

import json
from datetime import UTC, datetime

from sqlalchemy import Engine, select
from sqlalchemy.orm import Session

import loadsim
from loadsim.analysis.metric_registry import VIRTUAL_LOAD_METRICS
from loadsim.jsonsafe import finite_or_none
from loadsim.storage.models import BenchConfigVersion, Run

__all__ = ["run_load", "run_metadata", "utc_text"]


def utc_text(value: datetime | None) -> str:
    """ISO 8601 text of a stored time, in UTC ("" for None)."""
    return "" if value is None else value.astimezone(UTC).isoformat()


def _json(value) -> str:
    return json.dumps(finite_or_none(value), sort_keys=True)


def run_load(run: Run) -> dict | None:
    """A run's virtual load (None without one): its ``model``, its ``parameters`` (the profile's
    section), the ``analysis`` it was admitted by (margins and rendered dual-ten band, on the run's
    bench with the run's controller settings) and the ``measured`` rendered-stiffness metrics."""
    from loadsim.analysis.rendered import load_analysis  # numerical: only for a run with a load
    from loadsim.physics.bench import BenchConfig
    from loadsim.profiles import Profile

    load = Profile.model_validate(run.profile_snapshot).virtual_load
    if load is None:
        return None
    bench = BenchConfig.model_validate({**run.bench_snapshot, "controller": run.controller})
    measured = {name: run.metrics[name] for name in VIRTUAL_LOAD_METRICS if name in (run.metrics or {})}
    parameters = load.model_dump(mode="json", exclude={"model"})
    return finite_or_none(
        {"model": load.model, "parameters": parameters, "analysis": load_analysis(bench, load).as_dict(bode=False), "measured": measured}
    )


def run_metadata(engine: Engine, run: Run) -> dict[str, str | float | int]:
    """Flat metadata of a run for file headers: text and numbers only, dicts as JSON text."""
    with Session(engine) as reader:
        config_version = reader.scalar(select(BenchConfigVersion.version).where(BenchConfigVersion.id == run.bench_config_version_id))
    return {
        "id": run.id,
        "profile_name": run.profile_name,
        "state": run.state,
        "period_s": float(run.period_s),
        "samples": int(run.samples),
        "duration_s": float(run.duration_s),
        "created_at": utc_text(run.created_at),
        "started_at": utc_text(run.started_at),
        "ended_at": utc_text(run.ended_at),
        "software_version": run.software_version or "",
        "exported_by": f"loadsim {loadsim.__version__}",
        "bench_config_version_id": int(run.bench_config_version_id),
        "bench_config_version": int(config_version or 0),
        "controller_json": _json(run.controller),
        "limits_json": _json(run.limits),
        "profile_json": _json(run.profile_snapshot),
        "metrics_json": _json(run.metrics),
        "trip_cause_json": _json(run.trip_cause),
        "virtual_load_json": _json(run_load(run)),
    }

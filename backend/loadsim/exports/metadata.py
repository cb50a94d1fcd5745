"""A stored run's metadata for file headers: flat text and numbers."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

from sqlalchemy import Engine, select
from sqlalchemy.orm import Session

import loadsim
from loadsim.analysis.metric_registry import VIRTUAL_LOAD_METRICS
from loadsim.jsonsafe import finite_or_none
from loadsim.storage.models import BenchConfigVersion, Run

__all__ = ["STREAM_COUNTS", "run_load", "run_metadata", "utc_text"]

#: A streamed virtual load's counters, as its run's timing records them (runtime.external_load.Stream).
STREAM_COUNTS = ("frames", "dropped", "malformed", "lost", "late")


def utc_text(value: datetime | None) -> str:
    """ISO 8601 text of a stored time, in UTC ("" for None)."""
    return "" if value is None else value.astimezone(UTC).isoformat()


def _json(value) -> str:
    return json.dumps(finite_or_none(value), sort_keys=True)


def run_load(run: Run) -> dict | None:
    """A run's virtual load (None without one): its ``model``, its ``parameters`` (the profile's
    section), the ``analysis`` it was admitted by (margins and rendered dual-ten band, on the run's
    bench with the run's controller settings; None for a load that is not compiled) and the ``measured`` rendered-stiffness metrics."""
    from loadsim.analysis.rendered import load_analysis  # numerical: only for a run with a load
    from loadsim.physics.bench import BenchConfig
    from loadsim.profiles import COMPILED_MODELS, Profile

    load = Profile.model_validate(run.profile_snapshot).virtual_load
    if load is None:
        return None
    bench = BenchConfig.model_validate({**run.bench_snapshot, "controller": run.controller})
    measured = {name: run.metrics[name] for name in VIRTUAL_LOAD_METRICS if name in (run.metrics or {})}
    parameters = load.model_dump(mode="json", exclude={"model"})
    analysis = load_analysis(bench, load).as_dict(bode=False) if load.model in COMPILED_MODELS else None
    return finite_or_none({"model": load.model, "parameters": parameters, "analysis": analysis, "measured": measured})


def run_metadata(engine: Engine, run: Run) -> dict[str, str | float | int]:
    """Flat metadata of a run for file headers: text and numbers only, dicts as JSON text."""
    load = run.profile_snapshot.get("virtual_load") or {}
    stream = (run.timing or {}).get("virtual_load") or {}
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
        "virtual_load_model": load.get("model", ""),
        "virtual_load_fmu": Path(load["path"]).name if load.get("model") == "fmu" else "",
        "virtual_load_fmu_sha256": (load.get("sha256") or "") if load.get("model") == "fmu" else "",
        **{f"virtual_load_stream_{key}": int(stream.get(key, 0)) for key in STREAM_COUNTS},
        "virtual_load_stream_max_gap_s": float(stream.get("max_gap_s", 0.0)),
        "compensator": (run.compensator or {}).get("method", ""),  # "" for a run stored before it was recorded
        "compensator_drive_id": int((run.compensator or {}).get("drive_id") or 0),  # 0: no drive played
        "compensator_json": _json(run.compensator),
    }

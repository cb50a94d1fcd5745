"""A stored run's samples, chunk by chunk in time order, and its metadata for file headers."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import closing
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np
from sqlalchemy import Engine, func, select
from sqlalchemy.orm import Session

import loadsim
from loadsim.channels import SIGNALS
from loadsim.jsonsafe import finite_or_none
from loadsim.storage.chunks import decode_rows
from loadsim.storage.models import BenchConfigVersion, Run, TraceChunk

__all__ = ["Chunk", "counted_chunks", "iter_chunks", "load_samples", "row_count", "run_metadata", "utc_text"]


@dataclass(frozen=True)
class Chunk:
    """Consecutive rows of a run: ``rows[i]`` is tick ``first_tick + i``."""

    first_tick: int
    rows: np.ndarray  # (n, len(SIGNALS)) float32

    def time_s(self, period_s: float) -> np.ndarray:
        return (self.first_tick + np.arange(len(self.rows), dtype=np.int64)) * period_s


def iter_chunks(engine: Engine, run_id: str) -> Iterator[Chunk]:
    """The run's chunks in tick order, read with a session of its own (one chunk in memory at a time)."""
    with Session(engine) as reader:
        ids = list(reader.scalars(select(TraceChunk.id).where(TraceChunk.run_id == run_id).order_by(TraceChunk.first_tick)))
        for chunk_id in ids:
            chunk = reader.get(TraceChunk, chunk_id)
            yield Chunk(chunk.first_tick, decode_rows(chunk.data, columns=len(SIGNALS)))
            reader.expunge(chunk)


def counted_chunks(engine: Engine, run_id: str) -> tuple[int, Iterator[Chunk]]:
    """The run's row count now, and its chunks holding exactly those rows.

    Chunks stored after the count (a run still recording) are left for the next read; the
    iterator raises ValueError at its end if chunks went missing (a run re-stored meanwhile).
    """
    n = row_count(engine, run_id)
    return n, _first_rows(engine, run_id, n)


def _first_rows(engine: Engine, run_id: str, n: int) -> Iterator[Chunk]:
    at = 0
    with closing(iter_chunks(engine, run_id)) as chunks:
        for chunk in chunks:
            if at + len(chunk.rows) > n:
                break
            yield chunk
            at += len(chunk.rows)
    if at != n:
        raise ValueError(f"run {run_id}: its chunks changed while being read ({at} of the {n} rows counted)")


def load_samples(engine: Engine, run_id: str) -> tuple[np.ndarray, np.ndarray]:
    """Every tick (int64) and row (float32, ``(n, len(SIGNALS))``) of the run, read into arrays made once."""
    n, chunks = counted_chunks(engine, run_id)
    ticks = np.empty(n, dtype=np.int64)
    rows = np.empty((n, len(SIGNALS)), dtype=np.float32)
    at = 0
    for chunk in chunks:
        count = len(chunk.rows)
        ticks[at : at + count] = np.arange(chunk.first_tick, chunk.first_tick + count)
        rows[at : at + count] = chunk.rows
        at += count
    return ticks, rows


def row_count(engine: Engine, run_id: str) -> int:
    """Rows stored for the run, from the chunk headers' row counts."""
    with Session(engine) as reader:
        return int(reader.scalar(select(func.coalesce(func.sum(TraceChunk.rows), 0)).where(TraceChunk.run_id == run_id)))


def utc_text(value: datetime | None) -> str:
    """ISO 8601 text of a stored time, in UTC ("" for None)."""
    return "" if value is None else value.astimezone(UTC).isoformat()


def _json(value) -> str:
    return json.dumps(finite_or_none(value), sort_keys=True)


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
    }

"""The trace repository: a stored run's samples read chunk by chunk (a tick range selected in
SQL), and the per-channel min/max decimation every view of a run uses.

Every reader of stored samples goes through here: ``GET /runs/{id}/data`` and ``/frf``, the
reports and the exports. Writers (the recorder) store :class:`~loadsim.storage.models.TraceChunk`
rows encoded by :mod:`loadsim.storage.chunks`.

Example
-------
>>> import numpy as np
>>> values = np.array([[0, 5], [9, 5], [1, 5], [2, 5], [3, -7], [4, 5]], dtype=np.float32)
>>> minmax_indices(values, 4).tolist()  # one bucket: column 0's extremes at 0 and 1, column 1's at 4 (and 0)
[0, 1, 4]
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import closing
from dataclasses import dataclass

import numpy as np
from sqlalchemy import Engine, func, select
from sqlalchemy.orm import Session

from loadsim.channels import SIGNALS
from loadsim.storage.chunks import decode_rows
from loadsim.storage.models import Run, TraceChunk

__all__ = [
    "Chunk",
    "Decimated",
    "counted_chunks",
    "decimate",
    "iter_chunks",
    "load_samples",
    "minmax_indices",
    "read_decimated",
    "row_count",
    "tick_range",
]

#: Chunks fetched per round trip while streaming (about 40 kB each at 1000 rows).
_FETCH_CHUNKS = 16
#: Ticks beyond this are beyond any run (2**62 ms is 146 million years), and fit a BIGINT.
_MAX_TICK = 2**62


@dataclass(frozen=True)
class Chunk:
    """Consecutive rows of a run: ``rows[i]`` is tick ``first_tick + i``."""

    first_tick: int
    rows: np.ndarray  # (n, len(SIGNALS)) float32

    def time_s(self, period_s: float) -> np.ndarray:
        return (self.first_tick + np.arange(len(self.rows), dtype=np.int64)) * period_s


def tick_range(period_s: float, start_s: float | None = None, end_s: float | None = None) -> tuple[int | None, int | None]:
    """The first and last tick whose time lies in ``[start_s, end_s]`` (None: that side open).

    A time within a millionth of a period of a tick counts as that tick's, so ``end_s=0.7``
    includes tick 700 at 1 kHz although ``700 * 0.001`` is a hair above 0.7.
    """

    def tick(time_s: float | None, rounding) -> int | None:
        return None if time_s is None else rounding(min(max(time_s / period_s, -1.0), float(_MAX_TICK)))

    return tick(start_s, lambda t: math.ceil(t - 1e-6)), tick(end_s, lambda t: math.floor(t + 1e-6))


def _overlapping(query, run_id: str, first_tick: int | None, last_tick: int | None):
    """``query`` restricted to the run's chunks holding some tick in ``[first_tick, last_tick]``."""
    query = query.where(TraceChunk.run_id == run_id)
    if first_tick is not None:
        query = query.where(TraceChunk.first_tick + TraceChunk.rows > first_tick)
    if last_tick is not None:
        query = query.where(TraceChunk.first_tick <= last_tick)
    return query


def iter_chunks(engine: Engine, run_id: str, first_tick: int | None = None, last_tick: int | None = None) -> Iterator[Chunk]:
    """The run's chunks holding some tick in ``[first_tick, last_tick]`` (None: open), whole and
    in tick order, streamed with a session of its own (a few chunks in memory at a time).

    Only those chunks are selected (in SQL, from their ``first_tick`` and ``rows`` columns) and
    decoded; a caller wanting exactly the range cuts the first and last (:func:`load_samples`).
    """
    query = _overlapping(select(TraceChunk.first_tick, TraceChunk.data), run_id, first_tick, last_tick)
    with Session(engine) as reader:
        recorded = _recorded_signals(reader.scalar(select(Run.channels).where(Run.id == run_id)))
        result = reader.execute(query.order_by(TraceChunk.first_tick).execution_options(yield_per=_FETCH_CHUNKS))
        for first, data in result:
            yield Chunk(first, _as_registry(decode_rows(data, columns=len(recorded)), recorded))


def _recorded_signals(channels: list[str] | None) -> tuple[str, ...]:
    """The stored columns of a run recorded with ``channels`` (none stored: the registry's)."""
    return tuple(c for c in channels if c != "time_s") if channels else SIGNALS


def _as_registry(rows: np.ndarray, recorded: tuple[str, ...]) -> np.ndarray:
    """Rows in the registry's columns: a run recorded before a channel existed reads NaN in it,
    and a channel the registry no longer has is left out."""
    if recorded == SIGNALS:
        return rows
    out = np.full((len(rows), len(SIGNALS)), np.nan, dtype=np.float32)
    for index, name in enumerate(recorded):
        if name in SIGNALS:
            out[:, SIGNALS.index(name)] = rows[:, index]
    return out


def row_count(engine: Engine, run_id: str, first_tick: int | None = None, last_tick: int | None = None) -> int:
    """Rows of the run's chunks holding some tick in ``[first_tick, last_tick]``, from their headers' row counts."""
    query = _overlapping(select(func.coalesce(func.sum(TraceChunk.rows), 0)), run_id, first_tick, last_tick)
    with Session(engine) as reader:
        return int(reader.scalar(query))


def counted_chunks(engine: Engine, run_id: str, first_tick: int | None = None, last_tick: int | None = None) -> tuple[int, Iterator[Chunk]]:
    """The row count of the run's chunks in the tick range now, and those chunks, holding exactly those rows.

    Chunks stored after the count (a run still recording) are left for the next read; the
    iterator raises ValueError at its end if chunks went missing (a run re-stored meanwhile).
    """
    n = row_count(engine, run_id, first_tick, last_tick)
    return n, _first_rows(iter_chunks(engine, run_id, first_tick, last_tick), run_id, n)


def _first_rows(chunks: Iterator[Chunk], run_id: str, n: int) -> Iterator[Chunk]:
    at = 0
    with closing(chunks):
        for chunk in chunks:
            if at + len(chunk.rows) > n:
                break
            yield chunk
            at += len(chunk.rows)
    if at != n:
        raise ValueError(f"run {run_id}: its chunks changed while being read ({at} of the {n} rows counted)")


def load_samples(engine: Engine, run_id: str, first_tick: int | None = None, last_tick: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The ticks (int64) and rows (float32, ``(n, len(SIGNALS))``) of the run within
    ``[first_tick, last_tick]`` (None: open), read into arrays made once."""
    n, chunks = counted_chunks(engine, run_id, first_tick, last_tick)
    lo = -1 if first_tick is None else first_tick
    hi = _MAX_TICK if last_tick is None else last_tick
    ticks = np.empty(n, dtype=np.int64)
    rows = np.empty((n, len(SIGNALS)), dtype=np.float32)
    at = 0
    for chunk in chunks:
        skip = max(0, lo - chunk.first_tick)
        count = max(0, min(len(chunk.rows), hi - chunk.first_tick + 1) - skip)
        ticks[at : at + count] = np.arange(chunk.first_tick + skip, chunk.first_tick + skip + count)
        rows[at : at + count] = chunk.rows[skip : skip + count]
        at += count
    return ticks[:at], rows[:at]


def minmax_indices(values: np.ndarray, max_points: int) -> np.ndarray:
    """Indices (ascending) of the samples that keep every channel's minimum and maximum of every bucket.

    ``values`` holds one column per channel and one row per sample, in time order. With at
    most ``max_points`` rows, every index is returned. Otherwise the rows are cut into
    ``buckets = max_points // (2 * channels)`` buckets of consecutive rows, the same buckets
    for every channel (bucket ``k`` starts at row ``k * n // buckets``), and the result is the
    union of the rows that are some channel's minimum or maximum in their bucket (on a tie the
    first such row; NaN is ignored, so a bucket of NaN alone keeps no row for that channel).
    Read at these rows, every channel shows exactly each bucket's minimum and maximum of the
    full-rate data, at their true times; there are at most ``2 * channels * buckets <=
    max_points`` of them (fewer where channels share rows).

    Raises
    ------
    ValueError
        If ``values`` is not two-dimensional, or if it has more than ``max_points`` rows and
        ``max_points`` is below ``2 * channels`` (not even one bucket fits).
    """
    if values.ndim != 2:
        raise ValueError(f"values must be (samples, channels), got shape {values.shape}")
    n, channels = values.shape
    if n <= max_points:
        return np.arange(n)
    buckets = max_points // (2 * channels)
    if buckets < 1:
        raise ValueError(f"max_points {max_points} is below 2 per channel ({2 * channels} for {channels} channels)")
    starts = np.arange(buckets, dtype=np.int64) * n // buckets
    bucket_of = np.repeat(np.arange(buckets), np.diff(starts, append=n))
    keep = np.zeros(n, dtype=bool)
    for reduce in (np.fmin, np.fmax):
        extremes = reduce.reduceat(values, starts, axis=0)
        for column, extreme in zip(values.T, extremes.T):
            hits = np.flatnonzero(column == extreme[bucket_of])
            first = np.ones(hits.size, dtype=bool)
            first[1:] = bucket_of[hits[1:]] != bucket_of[hits[:-1]]
            keep[hits[first]] = True
    return np.flatnonzero(keep)


@dataclass(frozen=True)
class Decimated:
    """Signals of a run at the times :func:`minmax_indices` keeps; ``samples``: how many the range held."""

    time_s: np.ndarray
    channels: dict[str, np.ndarray]  # float64, one value per time
    samples: int

    @property
    def decimated(self) -> bool:
        return len(self.time_s) < self.samples


def decimate(ticks: np.ndarray, rows: np.ndarray, period_s: float, names: Sequence[str], max_points: int) -> Decimated:
    """The signals ``names`` of stored ``ticks`` and ``rows``, min/max decimated together to at most ``max_points`` times."""
    columns = [SIGNALS.index(name) for name in names]
    index = minmax_indices(rows[:, columns], max_points)
    return Decimated(ticks[index] * period_s, {name: rows[index, c].astype(np.float64) for name, c in zip(names, columns)}, len(ticks))


def read_decimated(
    engine: Engine,
    run_id: str,
    period_s: float,
    names: Sequence[str],
    max_points: int,
    start_s: float | None = None,
    end_s: float | None = None,
) -> Decimated:
    """The run's signals ``names`` within ``[start_s, end_s]`` (None: open), read from the chunks of that range only, decimated."""
    ticks, rows = load_samples(engine, run_id, *tick_range(period_s, start_s, end_s))
    return decimate(ticks, rows, period_s, names, max_points)

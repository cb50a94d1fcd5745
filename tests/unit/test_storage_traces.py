"""The trace repository (loadsim.storage.traces): per-channel min/max decimation, and range reads
of a run stored in chunks in a real database (SQLite, and PostgreSQL when configured)."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session

from loadsim.channels import SIGNALS
from loadsim.storage.chunks import encode_rows
from loadsim.storage.models import TraceChunk
from loadsim.storage.traces import load_samples, minmax_indices, read_decimated, tick_range
from tests.extremes import assert_every_bucket_extreme
from tests.unit.test_storage_db import make_run_graph

PERIOD_S = 0.001
ROWS = 6543  # 6 chunks of 1000 rows and one of 543
CHUNK_ROWS = 1000
#: (sample, signal, value): spikes in different channels and, at every max_points below, different buckets.
SPIKES = (
    (100, "force_ref_n", 99.0),
    (1234, "command_v", 48.0),
    (3000, "force_n", -40.0),
    (4321, "spool_v", -80.0),
    (6000, "pressure_b_mpa", 61.0),
)
MAX_POINTS = (2 * len(SIGNALS), 100, 999, 2000, 6000)  # the least: one bucket per channel


def _samples() -> np.ndarray:
    """Random walks in every signal, one signal constant (ties everywhere), and the spikes."""
    rng = np.random.default_rng(16)
    rows = np.cumsum(rng.normal(scale=0.1, size=(ROWS, len(SIGNALS))), axis=0).astype(np.float32)  # within +-40
    rows[:, SIGNALS.index("load_position_mm")] = 0.0
    for sample, name, value in SPIKES:
        rows[sample, SIGNALS.index(name)] = value
    return rows


@pytest.fixture
def stored(migrated_engine):
    """A run with :func:`_samples` stored in recorder-sized chunks from tick 0."""
    rows = _samples()
    with Session(migrated_engine) as session:
        run = make_run_graph(session)
        for start in range(0, ROWS, CHUNK_ROWS):
            part = rows[start : start + CHUNK_ROWS]
            session.add(TraceChunk(run_id=run.id, first_tick=start, rows=len(part), data=encode_rows(part)))
        session.commit()
        return migrated_engine, run.id, rows


@pytest.mark.parametrize("max_points", MAX_POINTS)
def test_every_channel_keeps_its_own_extremes_of_every_bucket(max_points):
    rows = _samples()
    index = minmax_indices(rows, max_points)
    ticks = np.arange(ROWS)
    full = {name: rows[:, i] for i, name in enumerate(SIGNALS)}
    assert_every_bucket_extreme(ticks, full, ticks[index], {name: rows[index, i] for i, name in enumerate(SIGNALS)}, max_points)
    for sample, _, _ in SPIKES:
        assert sample in index
    assert len(index) > max_points // 2  # the union fills a good part of the budget


def test_a_range_within_max_points_is_every_sample():
    rows = _samples()[:500]
    assert minmax_indices(rows, 500).tolist() == list(range(500))
    assert minmax_indices(rows[:0], 10).size == 0


def test_fewer_than_two_points_per_channel_is_refused():
    with pytest.raises(ValueError, match="below 2 per channel"):
        minmax_indices(np.zeros((100, 3)), 5)
    assert minmax_indices(np.zeros((5, 3)), 5).size == 5  # nothing to decimate: fine
    with pytest.raises(ValueError, match="samples, channels"):
        minmax_indices(np.zeros(100), 10)


def test_nan_is_ignored():
    values = np.arange(40, dtype=np.float64).reshape(20, 2)
    values[3, 0] = np.nan
    values[10:20, 1] = np.nan  # the second bucket of column 1: NaN alone
    kept = minmax_indices(values, 8).tolist()  # 2 buckets of 10 samples
    assert kept == [0, 9, 10, 19]  # column 0: 0 and 9, 10 and 19; column 1: 0 and 9 (its NaN bucket keeps nothing)


@pytest.mark.parametrize("max_points", MAX_POINTS)
@pytest.mark.parametrize("names", [SIGNALS, ("command_v", "force_n", "spool_v")], ids=["all", "three"])
def test_a_stored_run_decimates_every_channel_over_the_whole_run_and_a_range(stored, max_points, names):
    engine, run_id, rows = stored
    full = {name: rows[:, SIGNALS.index(name)] for name in names}
    for start_s, end_s in ((None, None), (1.2345, 4.5678), (None, 2.5), (5.9991, None)):
        lo = 0 if start_s is None else int(np.ceil(start_s / PERIOD_S))
        hi = ROWS - 1 if end_s is None else int(np.floor(end_s / PERIOD_S))
        shown = read_decimated(engine, run_id, PERIOD_S, names, max_points, start_s, end_s)
        assert shown.samples == hi - lo + 1 and shown.decimated == (shown.samples > max_points)
        ticks = np.rint(shown.time_s / PERIOD_S).astype(np.int64)
        np.testing.assert_allclose(shown.time_s, ticks * PERIOD_S, rtol=0, atol=1e-12)
        part = {name: values[lo : hi + 1] for name, values in full.items()}
        assert_every_bucket_extreme(np.arange(lo, hi + 1), part, ticks, shown.channels, max_points)
    whole = read_decimated(engine, run_id, PERIOD_S, names, max_points)
    for sample, name, value in SPIKES:
        if name in names:
            assert value in whole.channels[name] and sample * PERIOD_S in whole.time_s


def test_a_range_read_is_exactly_the_range(stored):
    engine, run_id, rows = stored
    ticks, got = load_samples(engine, run_id, *tick_range(PERIOD_S, 0.3, 0.7))
    assert ticks.tolist() == list(range(300, 701))  # 0.3 and 0.7 s included although 700 * 0.001 > 0.7
    assert np.array_equal(got.view(np.uint32), rows[300:701].view(np.uint32))
    ticks, got = load_samples(engine, run_id, 999, 1000)  # the last tick of one chunk, the first of the next
    assert ticks.tolist() == [999, 1000] and np.array_equal(got, rows[999:1001])
    assert load_samples(engine, run_id, 7000, 8000)[0].size == 0  # past the end
    ticks, got = load_samples(engine, run_id)
    assert np.array_equal(ticks, np.arange(ROWS)) and np.array_equal(got, rows)


def test_a_range_read_selects_and_decodes_only_the_chunks_it_overlaps(stored):
    engine, run_id, _ = stored
    with Session(engine) as session:  # a corrupt chunk at ticks 3000..3999: reading it fails
        chunk = session.scalars(select(TraceChunk).where(TraceChunk.run_id == run_id, TraceChunk.first_tick == 3000)).one()
        chunk.data = chunk.data[:-5]
        session.commit()
    assert read_decimated(engine, run_id, PERIOD_S, SIGNALS, 100, 0.5, 2.999).samples == 2500
    assert read_decimated(engine, run_id, PERIOD_S, SIGNALS, 100, 4.0).samples == ROWS - 4000
    with pytest.raises(ValueError, match="corrupt trace chunk"):
        read_decimated(engine, run_id, PERIOD_S, SIGNALS, 100, 2.5, 3.0)


def test_tick_range_bounds():
    assert tick_range(PERIOD_S) == (None, None)
    assert tick_range(PERIOD_S, 2.0, 3.0) == (2000, 3000)
    assert tick_range(PERIOD_S, 0.0005, 0.0015) == (1, 1)
    first, last = tick_range(PERIOD_S, 1e300, 1e300)  # far beyond any run: still a BIGINT
    assert first == last == 2**62


def test_a_run_reads_by_the_channels_it_was_recorded_with(migrated_engine):
    """A run stored before a channel existed reads NaN in it, its other channels in their places;
    a channel the registry no longer has is left out (the registry may grow without migrations)."""
    older = [name for name in SIGNALS if name != "test_setpoint_mm"]  # recorded before the set-point was
    recorded = ["time_s", "retired_probe_v", *reversed(older)]  # another order, and a channel since retired
    rows = np.arange(30 * (len(recorded) - 1), dtype=np.float32).reshape(30, len(recorded) - 1)
    with Session(migrated_engine) as session:
        run = make_run_graph(session)
        run.channels = recorded
        session.add(TraceChunk(run_id=run.id, first_tick=0, rows=len(rows), data=encode_rows(rows)))
        session.commit()
        run_id = run.id
    ticks, got = load_samples(migrated_engine, run_id)
    assert got.shape == (30, len(SIGNALS)) and list(ticks) == list(range(30))
    assert np.isnan(got[:, SIGNALS.index("test_setpoint_mm")]).all()
    for index, name in enumerate(recorded[1:]):
        if name in SIGNALS:
            np.testing.assert_array_equal(got[:, SIGNALS.index(name)], rows[:, index])

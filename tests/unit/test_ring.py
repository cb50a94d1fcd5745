"""The shared-memory trace ring: round trip, lost rows, a reader in another process, costs."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import time
from multiprocessing.shared_memory import SharedMemory
from pathlib import Path

import numpy as np
import pytest

from loadsim.runtime.ring import RingFormatError, TraceRing

COLUMNS = 11
ROOT = Path(__file__).resolve().parents[2]


def _row(tick: int) -> np.ndarray:
    """The known row of a tick: exact in float32 for every tick these tests write."""
    return np.float32(tick) + np.arange(COLUMNS, dtype=np.float32)


def _rows(ticks: np.ndarray) -> np.ndarray:
    return np.asarray(ticks, dtype=np.float32)[:, None] + np.arange(COLUMNS, dtype=np.float32)


@pytest.fixture
def ring():
    writer = TraceRing.create(None, 16, COLUMNS)
    yield writer
    writer.close()
    writer.unlink()


def test_round_trip(ring):
    reader = TraceRing.attach(ring.name)
    try:
        assert (reader.capacity, reader.columns) == (16, COLUMNS)
        for tick in range(5):
            ring.write(tick, _row(tick))
        ticks, rows, cursor, lost = reader.read_since(0)
        assert ticks.tolist() == [0, 1, 2, 3, 4] and ticks.dtype == np.int64
        np.testing.assert_array_equal(rows, _rows(ticks))
        assert (cursor, lost) == (5, 0)
        ticks, rows, cursor, lost = reader.read_since(cursor)
        assert ticks.size == 0 and rows.shape == (0, COLUMNS) and (cursor, lost) == (5, 0)
        ring.write(5, _row(5))
        ticks, rows, cursor, lost = reader.read_since(cursor)
        assert ticks.tolist() == [5] and cursor == 6
    finally:
        reader.close()


def test_slow_reader_counts_lost_rows_then_gets_the_newest(ring):
    reader = TraceRing.attach(ring.name)
    try:
        for tick in range(100):
            ring.write(1000 + tick, _row(1000 + tick))
        ticks, rows, cursor, lost = reader.read_since(0)
        readable = ring.capacity - 1  # the slot after the newest row may be the writer's
        assert lost == 100 - readable and cursor == 100
        assert ticks.tolist() == list(range(1100 - readable, 1100))
        np.testing.assert_array_equal(rows, _rows(ticks))
        ring.write(1100, _row(1100))
        ticks, _, cursor, lost = reader.read_since(cursor)
        assert ticks.tolist() == [1100] and (cursor, lost) == (101, 0)
    finally:
        reader.close()


def test_max_rows_returns_the_oldest_first(ring):
    for tick in range(10):
        ring.write(tick, _row(tick))
    ticks, _, cursor, lost = ring.read_since(2, max_rows=3)
    assert ticks.tolist() == [2, 3, 4] and (cursor, lost) == (5, 0)
    ticks, _, cursor, _ = ring.read_since(cursor)
    assert ticks.tolist() == list(range(5, 10)) and cursor == 10


def test_write_many_wraps_and_keeps_the_last_lap(ring):
    ring.write_many(0, _rows(np.arange(10)))
    ring.write_many(10, _rows(np.arange(10, 20)))  # wraps around slot 15
    ticks, rows, cursor, lost = ring.read_since(10)
    assert ticks.tolist() == list(range(10, 20)) and (cursor, lost) == (20, 0)
    np.testing.assert_array_equal(rows, _rows(ticks))
    ring.write_many(20, _rows(np.arange(20, 70)))  # more than the capacity in one call
    ticks, rows, cursor, lost = ring.read_since(cursor)
    assert ticks.tolist() == list(range(55, 70)) and (cursor, lost) == (70, 35)
    np.testing.assert_array_equal(rows, _rows(ticks))


def test_latest(ring):
    assert ring.latest(4)[0].size == 0
    for tick in range(40):
        ring.write(tick, _row(tick))
    ticks, rows = ring.latest(4)
    assert ticks.tolist() == [36, 37, 38, 39]
    np.testing.assert_array_equal(rows, _rows(ticks))
    assert ring.latest(100)[0].tolist() == list(range(25, 40))


def test_bad_cursor_is_refused(ring):
    ring.write(0, _row(0))
    with pytest.raises(ValueError, match="cursor"):
        ring.read_since(2)


def test_reader_never_modifies_the_block(ring):
    for tick in range(37):
        ring.write(tick, _row(tick))
    before = bytes(ring._shm.buf)
    reader = TraceRing.attach(ring.name)
    try:
        reader.read_since(0)
        reader.read_since(30, max_rows=2)
        reader.latest(5)
        with pytest.raises(ValueError):
            reader.write(37, _row(37))  # its views are read-only
        with pytest.raises(ValueError):
            reader.unlink()
    finally:
        reader.close()
    assert bytes(ring._shm.buf) == before


def test_attach_refuses_a_block_that_is_not_a_ring():
    shm = SharedMemory(create=True, size=4096)
    try:
        with pytest.raises(RingFormatError, match="not a trace ring"):
            TraceRing.attach(shm.name)
    finally:
        shm.close()
        shm.unlink()


def _spawned_reader(name: str, want: int, deadline_s: float, results) -> None:
    """Follow the ring from its current end, checking every row; report counts and checks.

    The writer of these tests writes row ``k`` with tick ``k``, so the ticks a read returns
    must be exactly ``cursor + lost ... new_cursor - 1``.
    """
    reader = TraceRing.attach(name)
    cursor = start = reader.written
    got = lost = 0
    in_order = values_ok = True
    stop = time.monotonic() + deadline_s
    while got < want and time.monotonic() < stop:
        ticks, rows, new_cursor, missed = reader.read_since(cursor)
        in_order &= np.array_equal(ticks, np.arange(cursor + missed, new_cursor))
        values_ok &= np.array_equal(rows, _rows(ticks))
        got += ticks.size
        lost += missed
        cursor = new_cursor
        time.sleep(0.0002)
    reader.close()
    results.put({"got": got, "lost": lost, "span": cursor - start, "in_order": bool(in_order), "values_ok": bool(values_ok)})


@pytest.mark.parametrize(
    ("capacity", "burst", "pause_s"),
    [
        (256, 20, 0.0005),  # bursts of 20 rows, ~30 kHz: the reader keeps up
        (32, 2000, 0.0),  # the writer flat out (~1 row/us) laps the reader, also mid-copy
    ],
    ids=["keeps-up", "lapped"],
)
def test_reader_in_another_process_follows_the_writer(capacity, burst, pause_s):
    ctx = multiprocessing.get_context("spawn")
    writer = TraceRing.create(None, capacity, COLUMNS)
    results = ctx.Queue()
    child = ctx.Process(target=_spawned_reader, args=(writer.name, 20_000, 20.0, results))
    try:
        child.start()
        tick = 0
        stop = time.monotonic() + 60.0
        while child.is_alive() and time.monotonic() < stop:
            for _ in range(burst):
                writer.write(tick, _row(tick))
                tick += 1
            time.sleep(pause_s)
        report = results.get(timeout=10)
        child.join(timeout=10)
    finally:
        if child.is_alive():
            child.kill()
        writer.close()
        writer.unlink()
    assert report["in_order"] and report["values_ok"], report
    assert report["got"] + report["lost"] == report["span"], report
    assert report["got"] >= 20_000 if pause_s else report["lost"] > 0, report


_TRACKER_SCRIPT = """
import multiprocessing, subprocess, sys
from loadsim.runtime.ring import TraceRing
from tests.unit.test_ring import _spawned_reader

if __name__ == "__main__":
    writer = TraceRing.create(None, 64, 11)
    same = TraceRing.attach(writer.name)  # a reader in the writer's process
    ctx = multiprocessing.get_context("spawn")
    results = ctx.Queue()
    child = ctx.Process(target=_spawned_reader, args=(writer.name, 0, 1.0, results))
    child.start()
    results.get(timeout=60)
    child.join(timeout=60)
    other = subprocess.run(
        [sys.executable, "-c", "from loadsim.runtime.ring import TraceRing; TraceRing.attach(%r).close()" % writer.name],
        capture_output=True, text=True, timeout=60,
    )
    sys.stderr.write(other.stderr)
    TraceRing.attach(writer.name).close()  # still there after an unrelated reader exited
    same.close()
    writer.close()
    writer.unlink()
    print("done")
"""


def test_readers_leave_the_writers_block_and_the_resource_tracker_alone(tmp_path):
    """Readers in the writer's process, a spawned child and an unrelated process; no tracker noise."""
    script = tmp_path / "tracker_check.py"
    script.write_text(_TRACKER_SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # the spawned child imports this test module
    done = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "done"
    assert "resource_tracker" not in done.stderr and "Traceback" not in done.stderr, done.stderr


def test_write_cost_from_python(ring, capsys):
    row = _row(0)
    n = 50_000
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for tick in range(n):
            ring.write(tick, row)
        best = min(best, (time.perf_counter() - t0) / n)
    with capsys.disabled():
        print(f"\nTraceRing.write, {COLUMNS} float32 columns: {best * 1e6:.2f} us per row (best of 3 x {n})")

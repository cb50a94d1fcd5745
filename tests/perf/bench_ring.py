"""Benchmark of the trace ring and the run journal from Python; prints one table of medians.

Run from the repository root: ``.venv/bin/python tests/perf/bench_ring.py [--repeat N]``.
Not collected by pytest (the file name does not start with ``test_``).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from perfkit import median_s, print_table

from loadsim.channels import SIGNALS
from loadsim.runtime.journal import JournalWriter, read_journal
from loadsim.runtime.ring import TraceRing

COLUMNS = len(SIGNALS)
PERIOD_US = 1000.0
FLUSH_ROWS = 50  # rows between flushes at 1 kHz with the worker's 50 ms flush interval


def ring_write_us(repeat: int, rows: int = 20_000) -> float:
    """TraceRing.write, one row per call, as the worker calls it every tick."""
    ring = TraceRing.create(None, 4096, COLUMNS)
    row = np.arange(COLUMNS, dtype=np.float32)

    def run() -> None:
        for tick in range(rows):
            ring.write(tick, row)

    try:
        return median_s(run, repeat) / rows * 1e6
    finally:
        ring.close()
        ring.unlink()


def ring_write_many_us(repeat: int, calls: int = 2_000) -> float:
    """TraceRing.write_many of FLUSH_ROWS rows, per call."""
    ring = TraceRing.create(None, 4096, COLUMNS)
    block = np.ones((FLUSH_ROWS, COLUMNS), dtype=np.float32)

    def run() -> None:
        for i in range(calls):
            ring.write_many(i * FLUSH_ROWS, block)

    try:
        return median_s(run, repeat) / calls * 1e6
    finally:
        ring.close()
        ring.unlink()


def ring_poll_us(repeat: int, polls: int = 2_000) -> float:
    """A reader's read_since that finds FLUSH_ROWS new rows (a 20 Hz live view)."""
    ring = TraceRing.create(None, 4096, COLUMNS)
    reader = TraceRing.attach(ring.name)
    ring.write_many(0, np.ones((4096 - 1, COLUMNS), dtype=np.float32))

    def run() -> None:
        for _ in range(polls):
            reader.read_since(ring.written - FLUSH_ROWS)

    try:
        return median_s(run, repeat) / polls * 1e6
    finally:
        reader.close()
        ring.close()
        ring.unlink()


def ring_read_rows_per_s(repeat: int, capacity: int = 65_536) -> float:
    """A reader copying a full ring in one read_since."""
    ring = TraceRing.create(None, capacity, COLUMNS)
    reader = TraceRing.attach(ring.name)
    ring.write_many(0, np.ones((capacity, COLUMNS), dtype=np.float32))
    try:
        return (capacity - 1) / median_s(lambda: reader.read_since(ring.written - capacity + 1), repeat)
    finally:
        reader.close()
        ring.close()
        ring.unlink()


def journal_append_us(directory: Path, repeat: int, rows: int = 1_000) -> float:
    """JournalWriter.append of one row, flush excluded (the buffer holds every row)."""
    writer = JournalWriter(directory / "append.journal", {}, buffer_rows=rows + 1)
    row = np.arange(COLUMNS, dtype=np.float32)
    times = []
    for r in range(repeat + 1):
        t0 = time.perf_counter()
        for i in range(rows):
            writer.append(r * rows + i, row)
        times.append(time.perf_counter() - t0)
        writer.flush()
    writer.close({})
    return statistics.median(times[1:]) / rows * 1e6


def journal_flush_us(directory: Path, repeat: int, frames: int = 200) -> float:
    """JournalWriter.flush of FLUSH_ROWS rows: one frame, CRC and os.write into the page cache."""
    writer = JournalWriter(directory / "flush.journal", {})
    row = np.arange(COLUMNS, dtype=np.float32)
    times = []
    for f in range(max(frames, repeat)):
        for i in range(FLUSH_ROWS):
            writer.append(f * FLUSH_ROWS + i, row)
        t0 = time.perf_counter()
        writer.flush()
        times.append(time.perf_counter() - t0)
    writer.close({})
    return statistics.median(times[1:]) * 1e6


def journal_not_due_ns(directory: Path, repeat: int, calls: int = 20_000) -> float:
    """JournalWriter.flush_if_due when no flush is due (every other tick)."""
    writer = JournalWriter(directory / "due.journal", {})
    writer.flush_if_due(0.0)

    def run() -> None:
        for _ in range(calls):
            writer.flush_if_due(0.01)

    try:
        return median_s(run, repeat) / calls * 1e9
    finally:
        writer.close({})


def journal_read_s(directory: Path, repeat: int, seconds: int = 60) -> tuple[float, int]:
    """read_journal of ``seconds`` of rows at 1 kHz in frames of FLUSH_ROWS; and its size in bytes."""
    path = directory / "read.journal"
    writer = JournalWriter(path, {"period_s": 0.001})
    block = np.ones((FLUSH_ROWS, COLUMNS), dtype=np.float32)
    for f in range(seconds * 1000 // FLUSH_ROWS):
        for i in range(FLUSH_ROWS):
            writer.append(f * FLUSH_ROWS + i, block[i])
        writer.flush()
    writer.close({})
    return median_s(lambda: read_journal(path), repeat), path.stat().st_size


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="timed repetitions per figure (median)")
    args = parser.parse_args(argv)
    r = max(1, args.repeat)

    write_us = ring_write_us(r)
    many_us = ring_write_many_us(r)
    poll_us = ring_poll_us(r)
    read_rate = ring_read_rows_per_s(r)
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        append_us = journal_append_us(directory, r)
        flush_us = journal_flush_us(directory, r)
        due_ns = journal_not_due_ns(directory, r)
        read_s, size = journal_read_s(directory, r)
    row_bytes = 4 * COLUMNS

    rows = [
        ("TraceRing.write, 1 row", f"{write_us:.2f}", "us", f"{write_us / PERIOD_US:.2%} of the 1 ms tick"),
        (f"TraceRing.write_many, {FLUSH_ROWS} rows", f"{many_us:.2f}", "us", f"{many_us / FLUSH_ROWS:.3f} us per row"),
        (f"TraceRing.read_since, {FLUSH_ROWS} new rows", f"{poll_us:.2f}", "us", "one 20 Hz live-view poll"),
        (
            "TraceRing.read_since, full 65536-row ring",
            f"{read_rate / 1e6:.1f}",
            "Mrow/s",
            f"{read_rate * (8 + row_bytes) / 1e9:.2f} GB/s of ticks + values",
        ),
        ("JournalWriter.append, 1 row", f"{append_us:.2f}", "us", f"{append_us / PERIOD_US:.2%} of the 1 ms tick"),
        (f"JournalWriter.flush, {FLUSH_ROWS} rows", f"{flush_us:.1f}", "us", f"one {24 + FLUSH_ROWS * row_bytes} B frame, once per 50 ms"),
        ("JournalWriter.flush_if_due, not due", f"{due_ns:.0f}", "ns", "every tick between flushes"),
        ("read_journal, 60 s at 1 kHz", f"{read_s * 1e3:.1f}", "ms", f"{size / 1e6:.1f} MB, {60_000 / read_s / 1e6:.1f} Mrow/s"),
    ]

    print_table(f"bench_ring: median of {r} runs after warm-up, {COLUMNS} float32 columns per row", rows)


if __name__ == "__main__":
    main()

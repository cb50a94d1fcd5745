"""The run journal: round trip, torn and corrupt frames, refusals, and a SIGKILLed writer."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from loadsim.analysis.records import Record
from loadsim.channels import SIGNALS
from loadsim.runtime.journal import JournalFormatError, JournalWriter, read_journal

COLUMNS = len(SIGNALS)
HEADER = {"run_id": "r1", "period_s": 0.001, "channels": list(SIGNALS), "bench": {"name": "metu-2014"}}
FRAME_HEADER = 24


def _rows(ticks: np.ndarray) -> np.ndarray:
    """The known rows of some ticks: exact in float32."""
    return np.asarray(ticks, dtype=np.float32)[:, None] * 0.5 + np.arange(COLUMNS, dtype=np.float32)


def _write(path: Path, ticks: range, flush_every: int, end: dict | None = None) -> list[int]:
    """Append ``ticks`` flushing every ``flush_every`` rows; return the file size after each frame."""
    writer = JournalWriter(path, HEADER)
    sizes = []
    for i, tick in enumerate(ticks):
        writer.append(tick, _rows([tick])[0])
        if (i + 1) % flush_every == 0:
            writer.flush()
            sizes.append(path.stat().st_size)
    if end is not None:
        writer.close(end)
    return sizes


def test_round_trip(tmp_path):
    path = tmp_path / "run.journal"
    _write(path, range(250), 50, end={"end_state": "done", "rows": 250})
    contents = read_journal(path)
    assert contents.header == HEADER and contents.columns == COLUMNS
    assert contents.ticks.tolist() == list(range(250)) and contents.frames == 5
    np.testing.assert_array_equal(contents.rows, _rows(contents.ticks))
    assert contents.trailer == {"end_state": "done", "rows": 250}
    assert contents.contiguous and not contents.torn_tail and not contents.corrupt and contents.problem is None
    record = contents.record()
    assert isinstance(record, Record) and len(record) == 250 and record.first_tick == 0
    assert record.period_s == 0.001 and record.samples.dtype == np.float32
    assert record.meta["run_id"] == "r1" and record.meta["end"]["end_state"] == "done"
    assert contents.record(0.002).period_s == 0.002


def test_a_close_without_waiting_leaves_the_file_whole_and_fsyncs_on_a_thread(tmp_path, monkeypatch):
    """``close(end, wait=False)`` returns with every row and the trailer in the file, readable at
    once, while the fsync (held back here) is still to come on the sync thread, which then does it."""
    synced, release = [], threading.Event()

    def slow_fsync(fd):
        assert release.wait(10)
        synced.append(threading.current_thread().name)

    monkeypatch.setattr("loadsim.runtime.journal.os.fsync", slow_fsync)
    path = tmp_path / "run.journal"
    writer = JournalWriter(path, HEADER)
    for tick in range(30):
        writer.append(tick, _rows([tick])[0])
    writer.close({"end_state": "done", "rows": 30}, wait=False)
    contents = read_journal(path)
    assert contents.trailer == {"end_state": "done", "rows": 30} and contents.ticks.tolist() == list(range(30))
    assert synced == []  # the fsync has not happened, yet close returned
    release.set()
    deadline = time.monotonic() + 10
    while not synced and time.monotonic() < deadline:
        time.sleep(0.01)
    assert synced == ["journal-sync"]


def test_buffer_full_flushes_by_itself_and_flush_if_due_paces(tmp_path):
    path = tmp_path / "run.journal"
    writer = JournalWriter(path, HEADER, buffer_rows=8)
    for tick in range(20):
        writer.append(tick, _rows([tick])[0])
    assert read_journal(path).ticks.tolist() == list(range(16))  # two full buffers written
    assert writer.flush_if_due(10.0) and not writer.flush_if_due(10.04) and writer.flush_if_due(10.05)
    assert read_journal(path).ticks.tolist() == list(range(20))
    writer.close({})


def test_a_skipped_tick_starts_a_new_frame_and_breaks_contiguity(tmp_path):
    path = tmp_path / "run.journal"
    writer = JournalWriter(path, HEADER)
    for tick in [100, 101, 102, 200, 201]:
        writer.append(tick, _rows([tick])[0])
    writer.close({"end_state": "done"})
    contents = read_journal(path)
    assert contents.ticks.tolist() == [100, 101, 102, 200, 201] and contents.frames == 2
    assert not contents.contiguous and not contents.torn_tail
    with pytest.raises(ValueError, match="not contiguous"):
        contents.record()


def test_first_tick_of_the_record_comes_from_the_first_frame(tmp_path):
    path = tmp_path / "run.journal"
    _write(path, range(5000, 5100), 30, end={})
    record = read_journal(path).record()
    assert record.first_tick == 5000 and len(record) == 100
    assert record.time_s[0] == pytest.approx(5.0)


def test_empty_journal(tmp_path):
    path = tmp_path / "run.journal"
    JournalWriter(path, HEADER).close({"end_state": "failed"})
    contents = read_journal(path)
    assert contents.frames == 0 and contents.rows.shape == (0, COLUMNS) and contents.trailer == {"end_state": "failed"}
    assert len(contents.record()) == 0


def test_torn_tail_keeps_every_earlier_frame(tmp_path):
    path = tmp_path / "run.journal"
    sizes = _write(path, range(200), 50)  # never closed: no trailer
    data = path.read_bytes()
    last_start, end = sizes[-2], sizes[-1]
    assert end == len(data)
    for cut in sorted(
        {last_start + 1, last_start + 4, last_start + FRAME_HEADER - 1, last_start + FRAME_HEADER, last_start + 100, end - 1}
    ):
        path.write_bytes(data[:cut])
        contents = read_journal(path)
        assert contents.torn_tail and not contents.corrupt, cut
        assert contents.ticks.tolist() == list(range(150)) and contents.contiguous and contents.trailer is None
        np.testing.assert_array_equal(contents.rows, _rows(contents.ticks))
        assert f"byte {last_start}" in contents.problem
    path.write_bytes(data[:last_start])  # cut exactly between frames: nothing torn
    contents = read_journal(path)
    assert contents.ticks.size == 150 and not contents.torn_tail and contents.problem is None


def test_torn_trailer_keeps_every_row(tmp_path):
    path = tmp_path / "run.journal"
    _write(path, range(100), 50, end={"end_state": "done"})
    path.write_bytes(path.read_bytes()[:-3])
    contents = read_journal(path)
    assert contents.ticks.size == 100 and contents.trailer is None and contents.torn_tail


def test_zeros_after_the_last_frame_are_a_torn_tail(tmp_path):
    path = tmp_path / "run.journal"
    _write(path, range(100), 50)
    with path.open("ab") as handle:
        handle.write(bytes(4096))  # unwritten blocks after a power cut read as zeros
    contents = read_journal(path)
    assert contents.ticks.size == 100 and contents.torn_tail and not contents.corrupt


def test_flipped_byte_in_the_last_frame_is_caught_by_the_crc(tmp_path):
    path = tmp_path / "run.journal"
    sizes = _write(path, range(200), 50)
    for offset in (sizes[-2] + 8, sizes[-2] + FRAME_HEADER + 77):  # the frame's first tick, then its payload
        data = bytearray(path.read_bytes())
        data[offset] ^= 0x10
        damaged = tmp_path / f"flipped-{offset}.journal"
        damaged.write_bytes(bytes(data))
        contents = read_journal(damaged)
        assert contents.torn_tail and "CRC" in contents.problem
        assert contents.ticks.tolist() == list(range(150))


def test_corrupt_frame_in_the_middle_stops_the_reading_and_says_so(tmp_path):
    path = tmp_path / "run.journal"
    sizes = _write(path, range(200), 50, end={"end_state": "done"})
    data = bytearray(path.read_bytes())
    data[sizes[1] + FRAME_HEADER + 5] ^= 0x01  # payload of the third frame of four
    path.write_bytes(bytes(data))
    contents = read_journal(path)
    assert contents.corrupt and not contents.torn_tail
    assert contents.problem == f"byte {sizes[1]}: a CRC mismatch"
    assert contents.ticks.tolist() == list(range(100)) and contents.trailer is None


def test_files_that_are_not_journals_are_refused(tmp_path):
    good = tmp_path / "good.journal"
    _write(good, range(10), 5, end={})
    header = good.read_bytes()
    cases = {
        "empty": b"",
        "csv": b"time_s,force_n\n0.0,1.0\n",
        "short": header[:10],
        "version": header[:8] + (99).to_bytes(4, "little") + header[12:],
        "damaged header": header[:30] + b"#" + header[31:],
    }
    for name, data in cases.items():
        path = tmp_path / f"{name}.journal"
        path.write_bytes(data)
        with pytest.raises(JournalFormatError) as info:
            read_journal(path)
        assert isinstance(info.value, ValueError) and path.name in str(info.value), name
    with pytest.raises(JournalFormatError, match="version 99"):
        read_journal(tmp_path / "version.journal")


def test_an_existing_file_is_never_overwritten(tmp_path):
    path = tmp_path / "run.journal"
    path.write_bytes(b"an earlier run")
    with pytest.raises(FileExistsError):
        JournalWriter(path, HEADER)
    assert path.read_bytes() == b"an earlier run"


_KILLED_WRITER = """
import sys, time
import numpy as np
from loadsim.runtime.journal import JournalWriter

writer = JournalWriter(sys.argv[1], {"period_s": 0.001})
columns = np.arange(writer.columns, dtype=np.float32)
start = time.monotonic()
for tick in range(60_000):  # at most a minute: the parent kills it long before
    writer.append(tick, np.float32(tick) * 0.5 + columns)
    writer.flush_if_due(time.monotonic(), 0.05)
    if tick % 10 == 0:
        print(tick, flush=True)
    pause = start + (tick + 1) * 0.001 - time.monotonic()
    if pause > 0:
        time.sleep(pause)
"""


def test_rows_survive_a_sigkill(tmp_path):
    """Every row appended more than ~100 ms before a SIGKILL reads back, contiguous from tick 0."""
    path = tmp_path / "killed.journal"
    seen: list[tuple[float, int]] = []  # (time the parent read the line, tick printed)
    with subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(path)], stdout=subprocess.PIPE, text=True) as child:

        def follow() -> None:
            for line in child.stdout:
                seen.append((time.monotonic(), int(line)))

        reader = threading.Thread(target=follow, daemon=True)
        reader.start()
        try:
            deadline = time.monotonic() + 60
            while not seen and child.poll() is None and time.monotonic() < deadline:
                time.sleep(0.01)
            assert seen, "the writer never started"
            time.sleep(0.5)
            killed_at = time.monotonic()
            os.kill(child.pid, signal.SIGKILL)
            assert child.wait(timeout=10) == -signal.SIGKILL
        finally:
            if child.poll() is None:
                child.kill()
                child.wait(timeout=10)
        reader.join(timeout=10)
    before = [tick for t, tick in seen if t <= killed_at - 0.1]
    assert before and before[-1] >= 100, seen[-5:]  # the test ran long enough to mean something
    contents = read_journal(path)
    assert contents.trailer is None and not contents.corrupt and contents.contiguous
    assert contents.ticks[0] == 0 and contents.ticks[-1] >= before[-1], (contents.ticks[-1], before[-1], seen[-1])
    np.testing.assert_array_equal(contents.rows, _rows(contents.ticks))

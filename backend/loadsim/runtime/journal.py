"""The run journal: an append-only file of record rows that survives a killed worker."""

from __future__ import annotations

import atexit
import json
import logging
import os
import queue
import struct
import threading
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from loadsim.analysis.records import Record
from loadsim.channels import SIGNALS
from loadsim.compiled import njit

__all__ = ["JournalWriter", "JournalContents", "JournalFormatError", "append_row", "read_journal", "start_background_sync"]

log = logging.getLogger("loadsim.journal")

MAGIC = b"LSJOURNL"
VERSION = 1
#: File header: magic, version u32, columns u32, JSON length u32, CRC32 of the JSON u32.
_HEAD = struct.Struct("<8sIIII")
ROWS_MAGIC = b"LSJR"
END_MAGIC = b"LSJE"
#: Frame header: magic, payload length u32, first tick u64, row count u32, CRC32 u32.
_FRAME = struct.Struct("<4sIQII")
_ROW_DTYPE = np.dtype("<f4")
# Layout of a writer's fill counters (int64).
_BUFFERED = 0  # rows in the buffer
_FIRST = 1  # tick of the first buffered row
_NEXT = 2  # tick after the newest appended row


class JournalFormatError(ValueError):
    """A file that is not a run journal, or one of a version this reader does not know."""


def _crc(frame: memoryview, payload_len: int) -> int:
    """CRC32 of a frame's tick and row count (bytes 8..20) and of its payload."""
    return zlib.crc32(frame[_FRAME.size : _FRAME.size + payload_len], zlib.crc32(frame[8:20]))


def _write_all(fd: int, data: memoryview) -> None:
    while data:
        data = data[os.write(fd, data) :]


class JournalWriter:
    """Append rows of one run to a new journal file; nothing in the hot path allocates or syncs.

    Rows collect in a preallocated buffer (compiled code appends with :func:`append_row`
    over :attr:`buffer`, then flushes between ticks once :attr:`full`); :meth:`flush` hands them to the kernel as one
    frame with a single ``os.write`` on an ``O_APPEND`` descriptor. Once ``write`` returns
    the bytes are in the page cache, which belongs to the kernel, not to the process: a
    SIGKILL, a crash or an exit without :meth:`close` loses only the rows not yet flushed.
    Only a kernel crash or a power cut can lose flushed rows; :meth:`close` fsyncs once.
    Flush at least every 100 ms (:meth:`flush_if_due` in the tick loop).

    File layout (little-endian). The file header, once:

    ====== ============== ========================================================
    offset field          meaning
    ====== ============== ========================================================
    0      magic          ``LSJOURNL`` (8 bytes)
    8      version u32    1
    12     columns u32    float32 values per row
    16     length u32     bytes of the JSON header
    20     crc u32        CRC32 of the JSON header
    24     JSON           the ``header`` dict, UTF-8
    ====== ============== ========================================================

    then frames, each a 24-byte frame header and a payload:

    ====== ============== ========================================================
    offset field          meaning
    ====== ============== ========================================================
    0      magic          ``LSJR`` rows, ``LSJE`` trailer (last frame, from close)
    4      length u32     payload bytes
    8      tick u64       rows: tick of the first row; trailer: tick after the last
    16     count u32      rows in the payload (0 in the trailer)
    20     crc u32        CRC32 of bytes 8..20 (tick, count) then of the payload
    24     payload        rows: count x columns float32; trailer: the ``end`` JSON
    ====== ============== ========================================================

    Rows in a frame have consecutive ticks; a tick that skips starts a new frame.

    Parameters
    ----------
    path
        A file that must not exist yet (a journal is never overwritten).
    header
        JSON-serialisable run metadata (run id, ``period_s``, channel names, snapshots).
    columns
        float32 values per row.
    buffer_rows
        Rows held between flushes; :meth:`append` flushes by itself when the buffer is full.
    """

    def __init__(self, path: str | Path, header: dict, columns: int = len(SIGNALS), buffer_rows: int = 1024):
        if columns < 1 or buffer_rows < 1:
            raise ValueError("a journal needs at least one column and one buffered row")
        text = json.dumps(header).encode("utf-8")
        self.path = Path(path)
        self.columns = columns
        self._capacity = buffer_rows
        self._row_bytes = columns * _ROW_DTYPE.itemsize
        # One preallocated frame: header fields, then the rows; the numpy buffer is a view of it.
        self._frame = bytearray(_FRAME.size + buffer_rows * self._row_bytes)
        self._view = memoryview(self._frame)
        self._rows = np.ndarray((buffer_rows, columns), _ROW_DTYPE, self._frame, _FRAME.size)
        self._fill = np.zeros(3, dtype=np.int64)
        self._due_s = float("-inf")
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
        _write_all(self._fd, memoryview(_HEAD.pack(MAGIC, VERSION, columns, len(text), zlib.crc32(text)) + text))

    @property
    def buffer(self) -> tuple[np.ndarray, np.ndarray]:
        """``(fill, rows)``: the arguments of :func:`append_row` for this journal."""
        return self._fill, self._rows

    @property
    def full(self) -> bool:
        """The buffer holds no more rows: flush before the next append."""
        return int(self._fill[_BUFFERED]) == self._capacity

    def append(self, tick: int, row: np.ndarray) -> None:
        """Buffer one row; a tick that does not follow the previous one starts a new frame."""
        if not append_row(self._fill, self._rows, tick, np.asarray(row, dtype=_ROW_DTYPE)):
            self.flush()
            append_row(self._fill, self._rows, tick, np.asarray(row, dtype=_ROW_DTYPE))
        if self.full:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as one frame (nothing when the buffer is empty)."""
        n = int(self._fill[_BUFFERED])
        if n == 0:
            return
        length = n * self._row_bytes
        _FRAME.pack_into(self._frame, 0, ROWS_MAGIC, length, int(self._fill[_FIRST]), n, 0)
        struct.pack_into("<I", self._frame, 20, _crc(self._view, length))
        _write_all(self._fd, self._view[: _FRAME.size + length])
        self._fill[_BUFFERED] = 0

    def flush_if_due(self, now_s: float, interval_s: float = 0.05) -> bool:
        """Flush when ``interval_s`` has passed since the last due flush; True if it was due."""
        if now_s < self._due_s:
            return False
        self.flush()
        self._due_s = now_s + interval_s
        return True

    def close(self, end: dict, wait: bool = True) -> None:
        """Flush, append the trailer (``end``: end state, timing ... as JSON), fsync, close.

        With ``wait`` false the fsync and the close are handed to a sync thread
        (:func:`start_background_sync`; the process drains it at exit); the file is complete,
        for any reader, when this returns, and only a kernel crash or a power cut before the
        fsync can lose its end.
        """
        self.flush()
        text = json.dumps(end).encode("utf-8")
        frame = bytearray(_FRAME.size + len(text))
        _FRAME.pack_into(frame, 0, END_MAGIC, len(text), int(self._fill[_NEXT]), 0, 0)
        frame[_FRAME.size :] = text
        struct.pack_into("<I", frame, 20, _crc(memoryview(frame), len(text)))
        _write_all(self._fd, memoryview(frame))
        fd, self._fd = self._fd, -1
        if wait:
            _sync_and_close(fd)
        else:
            start_background_sync()
            _SYNC_QUEUE.put((fd, self.path))


def _sync_and_close(fd: int, path: Path | None = None) -> None:
    """fsync and close ``fd``; on the sync thread (``path`` given) a failure is logged, not raised."""
    try:
        os.fsync(fd)
    except OSError:
        if path is None:
            raise
        log.exception("journal %s: fsync failed; its rows are in the page cache", path)
    finally:
        os.close(fd)


#: Journals closed without waiting, for the sync thread: (fd, path), or None to stop it.
_SYNC_QUEUE: queue.SimpleQueue = queue.SimpleQueue()
_sync_thread: threading.Thread | None = None


def _sync_forever() -> None:
    while (item := _SYNC_QUEUE.get()) is not None:
        _sync_and_close(*item)


def _drain_background_sync() -> None:
    """At exit: every journal handed to the sync thread synced and closed, then the thread stopped."""
    _SYNC_QUEUE.put(None)
    _sync_thread.join()


def start_background_sync() -> None:
    """Start the thread that fsyncs and closes the journals closed with ``wait=False`` (once;
    the real-time worker does it when it connects: a thread's start waits for the thread to
    run, which took up to 66 ms on a loaded machine). The process drains it at exit."""
    global _sync_thread
    if _sync_thread is None:
        _sync_thread = threading.Thread(target=_sync_forever, name="journal-sync", daemon=True)
        _sync_thread.start()
        atexit.register(_drain_background_sync)


@njit(cache=True)
def append_row(fill, rows, tick, row):
    """Buffer ``row`` at ``tick`` (see :attr:`JournalWriter.buffer`); False, and nothing
    buffered, when the buffer is full or ``tick`` does not follow the newest row."""
    n = fill[_BUFFERED]
    if n == rows.shape[0] or (n > 0 and tick != fill[_NEXT]):
        return False
    if n == 0:
        fill[_FIRST] = tick
    rows[n, :] = row
    fill[_BUFFERED] = n + 1
    fill[_NEXT] = tick + 1
    return True


@dataclass(frozen=True, eq=False)
class JournalContents:
    """What a journal holds, and how its end looked.

    ``trailer`` is the ``end`` dict of :meth:`JournalWriter.close`, None if the writer
    never closed. ``torn_tail``: the last frame was cut short or damaged (the writer was
    killed, or the machine went down, mid-write) and was dropped. ``corrupt``: a damaged
    frame with data after it; reading stopped there, the rest is not in ``rows``. In both
    cases ``problem`` names the byte offset and the fault. ``contiguous``: every frame
    starts at the tick after the previous one ends.
    """

    header: dict
    columns: int
    ticks: np.ndarray  # (rows,) int64
    rows: np.ndarray  # (rows, columns) float32
    frames: int
    trailer: dict | None
    torn_tail: bool
    corrupt: bool
    contiguous: bool
    problem: str | None

    def record(self, period_s: float | None = None) -> Record:
        """The rows as a Record from the first frame's tick (``period_s`` defaults to the header's)."""
        if not self.contiguous:
            raise ValueError("the journal's frames are not contiguous: a Record needs one row per tick")
        period_s = self.header.get("period_s") if period_s is None else period_s
        if period_s is None:
            raise ValueError("no period_s given and none in the journal header")
        first_tick = int(self.ticks[0]) if self.ticks.size else 0
        meta = dict(self.header, end=self.trailer, torn_tail=self.torn_tail, corrupt=self.corrupt)
        return Record(float(period_s), self.rows, first_tick=first_tick, meta=meta)


def _read_header(data: bytes, name: str) -> tuple[dict, int, int]:
    if len(data) < _HEAD.size or not data.startswith(MAGIC):
        raise JournalFormatError(f"{name}: not a run journal")
    _, version, columns, length, crc = _HEAD.unpack_from(data, 0)
    if version != VERSION:
        raise JournalFormatError(f"{name}: journal version {version}, this reader knows {VERSION}")
    text = data[_HEAD.size : _HEAD.size + length]
    if columns < 1 or len(text) != length or zlib.crc32(text) != crc:
        raise JournalFormatError(f"{name}: damaged journal header")
    try:
        header = json.loads(text)
    except ValueError:
        raise JournalFormatError(f"{name}: journal header is not JSON") from None
    if not isinstance(header, dict):
        raise JournalFormatError(f"{name}: journal header is not a JSON object")
    return header, columns, _HEAD.size + length


def _check_frame(data: bytes, at: int, row_bytes: int) -> tuple[str | None, bool]:
    """Why the frame at ``at`` cannot be used (None if it can), and whether it is the torn tail.

    It is the tail when nothing usable could follow it: it runs to or past the end of the
    file, or all that follows is zeros (unwritten blocks after a power cut).
    """
    rest = len(data) - at
    if rest < _FRAME.size:
        return "a frame header cut short", True
    magic, length, _, count, crc = _FRAME.unpack_from(data, at)
    if magic not in (ROWS_MAGIC, END_MAGIC):
        return "no frame magic", not any(memoryview(data)[at:])
    tail = _FRAME.size + length >= rest or not any(memoryview(data)[at:])
    if _FRAME.size + length > rest:
        return "a frame cut short", True
    if _crc(memoryview(data)[at:], length) != crc:
        return "a CRC mismatch", tail
    if magic == ROWS_MAGIC and (count == 0 or length != count * row_bytes):
        return f"{count} rows in {length} bytes", tail
    return None, False


def read_journal(path: str | Path) -> JournalContents:
    """Read a journal, complete or cut short; a damaged frame ends the reading (see JournalContents)."""
    path = Path(path)
    data = path.read_bytes()
    header, columns, at = _read_header(data, path.name)
    row_bytes = columns * _ROW_DTYPE.itemsize
    frames: list[tuple[int, int, int]] = []  # (first tick, row count, payload offset)
    trailer = None
    problem = None
    torn = False
    while at < len(data):
        reason, torn = _check_frame(data, at, row_bytes)
        if reason is None and trailer is not None:
            reason = "data after the trailer"
        if reason is not None:
            problem = f"byte {at}: {reason}"
            break
        magic, length, first, count, _ = _FRAME.unpack_from(data, at)
        if magic == END_MAGIC:
            try:
                trailer = json.loads(data[at + _FRAME.size : at + _FRAME.size + length])
            except ValueError:
                raise JournalFormatError(f"{path.name}: byte {at}: the trailer is not JSON") from None
        else:
            frames.append((first, count, at + _FRAME.size))
        at += _FRAME.size + length
    ticks = np.empty(sum(count for _, count, _ in frames), dtype=np.int64)
    rows = np.empty((ticks.size, columns), dtype=np.float32)
    i = 0
    for first, count, offset in frames:
        ticks[i : i + count] = np.arange(first, first + count)
        rows[i : i + count] = np.frombuffer(data, _ROW_DTYPE, count * columns, offset).reshape(count, columns)
        i += count
    contiguous = all(b[0] == a[0] + a[1] for a, b in zip(frames, frames[1:]))
    return JournalContents(
        header=header,
        columns=columns,
        ticks=ticks,
        rows=rows,
        frames=len(frames),
        trailer=trailer,
        torn_tail=problem is not None and torn,
        corrupt=problem is not None and not torn,
        contiguous=contiguous,
        problem=problem,
    )

"""A single-writer, many-reader ring of record rows in shared memory, read without locks."""

from __future__ import annotations

import os
import struct
import sys
from multiprocessing import resource_tracker
from multiprocessing.shared_memory import SharedMemory

import numpy as np

from loadsim.compiled import njit, store_release

__all__ = ["TraceRing", "RingFormatError", "write_row"]

MAGIC = b"LSRG"
VERSION = 1
#: Static part: magic, version u32, capacity u64, columns u64, writer's tracker id u64.
_STATIC = struct.Struct("=4sIQQQ")
#: The counters sit on their own cache line after the static part; rows start after them.
_WRITTEN_AT = 64
_COUNTERS = 2  # written, batch_end
_ROWS_AT = 128


class RingFormatError(ValueError):
    """A shared-memory block that is not a trace ring, or one of another version."""


def _tracker_id() -> int:
    """Identity of this process's resource tracker: the inode of the pipe it listens on.

    A spawned multiprocessing child inherits its parent's tracker pipe, so equal ids mean
    the two processes share one tracker.
    """
    return os.fstat(resource_tracker.getfd()).st_ino


class TraceRing:
    """Rows of ``columns`` float32 values, each with its tick, in a ring of ``capacity`` slots.

    One writer process publishes rows; any number of reader processes copy them out with a
    cursor of their own and never write to the block, so a slow or stuck reader cannot
    delay the writer, only lose rows (counted). The newest ``capacity - 1`` rows are
    readable: the slot after them may be the one the writer is filling.

    Block layout (native byte order; the block never leaves the machine):

    ====== ==================== ============================================================
    offset field                meaning
    ====== ==================== ============================================================
    0      magic ``LSRG``       4 bytes
    4      version u32          1
    8      capacity u64         slots in the ring
    16     columns u64          float32 values per row
    24     tracker u64          the writer's resource-tracker id (see :meth:`attach`)
    64     written u64          rows ever written; row ``k`` is in slot ``k % capacity``
    72     batch_end u64        end of the :meth:`write_many` batch being copied in
    128    ticks u64[capacity]  tick of the row in each slot
    ...    values f32[capacity, columns]
    ====== ==================== ============================================================

    Publication and memory ordering: the writer stores a row's tick and values, then
    ``written`` with one aligned 8-byte store; a reader loads ``written``, copies the rows
    below it, then loads the counters again and drops the rows the writer may have refilled
    meanwhile (row ``k`` is unsafe once the writer may be filling row ``k + capacity``).
    :func:`write_row` (compiled, what :meth:`write` and the worker's tick call) publishes
    with a release store, so on any processor the row is visible before the counter. The
    reader's steps are separate calls into numpy that the C compiler cannot reorder
    across, so what remains is the hardware's load order: x86-64 keeps it (TSO). ARM64
    does not, and Python has no barrier to issue; there a reader seeing the counter before
    the row is unlikely but not impossible. Such a stale row can reach only a live view
    or the recorder's copy; the run's journal is written from the worker's own buffer.
    """

    def __init__(self, shm: SharedMemory, owner: bool):
        if shm.size < _ROWS_AT or bytes(shm.buf[:4]) != MAGIC:
            raise RingFormatError(f"shared memory {shm.name!r} is not a trace ring")
        _, version, capacity, columns, _ = _STATIC.unpack_from(shm.buf, 0)
        if version != VERSION:
            raise RingFormatError(f"shared memory {shm.name!r}: ring version {version}, this reader knows {VERSION}")
        if capacity < 2 or columns < 1 or shm.size < _ROWS_AT + capacity * (8 + 4 * columns):
            raise RingFormatError(f"shared memory {shm.name!r}: inconsistent ring header")
        self._shm = shm
        self._owner = owner
        self.capacity = int(capacity)
        self.columns = int(columns)
        self._counters = np.ndarray((_COUNTERS,), np.uint64, shm.buf, _WRITTEN_AT)
        self._ticks = np.ndarray((self.capacity,), np.uint64, shm.buf, _ROWS_AT)
        self._values = np.ndarray((self.capacity, self.columns), np.float32, shm.buf, _ROWS_AT + 8 * self.capacity)
        if not owner:
            for view in (self._counters, self._ticks, self._values):
                view.flags.writeable = False

    @classmethod
    def create(cls, name: str | None, capacity_rows: int, columns: int) -> TraceRing:
        """Create the block (writer side); ``name=None`` picks a free name (see :attr:`name`)."""
        if capacity_rows < 2 or columns < 1:
            raise ValueError("a trace ring needs at least 2 rows and 1 column")
        shm = SharedMemory(name, create=True, size=_ROWS_AT + capacity_rows * (8 + 4 * columns))
        shm.buf[:_ROWS_AT] = bytes(_ROWS_AT)
        _STATIC.pack_into(shm.buf, 0, MAGIC, VERSION, capacity_rows, columns, _tracker_id())
        return cls(shm, owner=True)

    @classmethod
    def attach(cls, name: str) -> TraceRing:
        """Map an existing ring read-only (reader side); capacity and columns come from its header.

        Python before 3.13 registers every ``SharedMemory`` it opens with the process's
        resource tracker, which unlinks the block when the process exits: a reader leaving
        would destroy the writer's ring. So the reader withdraws that registration, unless
        it shares the writer's tracker (a reader in the writer's process or in a child it
        spawned): there the registration is the writer's own (the tracker keeps a set of
        names), it must stay so that the writer's :meth:`unlink`, or the tracker after a
        writer crash, can remove the block.
        """
        if sys.version_info >= (3, 13):
            shm = SharedMemory(name, track=False)
        else:
            shm = SharedMemory(name)
            if shm.size < _ROWS_AT or _STATIC.unpack_from(shm.buf, 0)[4] != _tracker_id():
                resource_tracker.unregister(shm._name, "shared_memory")  # the tracker's key: the name with its "/"
        try:
            return cls(shm, owner=False)
        except RingFormatError:
            shm.close()
            raise

    @property
    def name(self) -> str:
        """The block's name, to pass to :meth:`attach`."""
        return self._shm.name

    @property
    def written(self) -> int:
        """Rows ever written (the cursor just after the newest row)."""
        return int(self._counters[0])

    @property
    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The writer's views ``(counters, ticks, values)``, the arguments of :func:`write_row`."""
        if not self._owner:
            raise ValueError("only the writer writes to a trace ring")
        return self._counters, self._ticks, self._values

    def write(self, tick: int, row: np.ndarray) -> None:
        """Publish one row of ``columns`` values (writer only; a scalar fills the row)."""
        counters, ticks, values = self.arrays
        row = np.asarray(row, dtype=np.float32)
        write_row(counters, ticks, values, tick, np.full(self.columns, row) if row.ndim == 0 else row)

    def write_many(self, first_tick: int, rows: np.ndarray) -> None:
        """Publish rows with ticks ``first_tick, first_tick + 1, ...`` (writer only)."""
        rows = np.asarray(rows, dtype=np.float32).reshape(-1, self.columns)
        n = rows.shape[0]
        k, cap = self.written, self.capacity
        skip = max(0, n - cap)  # rows a full lap overwrites anyway
        self._counters[1] = k + n  # before any slot is touched: readers treat rows up to here as in flight
        ticks = np.arange(first_tick + skip, first_tick + n, dtype=np.uint64)
        start = (k + skip) % cap
        head = min(n - skip, cap - start)
        self._ticks[start : start + head] = ticks[:head]
        self._values[start : start + head] = rows[skip : skip + head]
        self._ticks[: n - skip - head] = ticks[head:]
        self._values[: n - skip - head] = rows[skip + head :]
        self._counters[0] = k + n

    def read_since(self, cursor: int, max_rows: int | None = None) -> tuple[np.ndarray, np.ndarray, int, int]:
        """Copies of the rows written after ``cursor``, oldest first; never blocks.

        Parameters
        ----------
        cursor
            Rows already consumed: 0 for everything still in the ring, :attr:`written` for
            only what comes next, or the ``new_cursor`` of the previous call.
        max_rows
            Return at most this many (the oldest ones); the rest wait for the next call.

        Returns
        -------
        ticks : (n,) int64
        rows : (n, columns) float32
        new_cursor : int
            ``cursor + lost + n``.
        lost : int
            Rows after ``cursor`` that were overwritten before they could be copied.
        """
        written = int(self._counters[0])
        if not 0 <= cursor <= written:
            raise ValueError(f"cursor {cursor} outside 0..{written} (a cursor of another ring?)")
        cap = self.capacity
        start = max(cursor, written - cap + 1)
        end = written if max_rows is None else min(written, start + max(0, max_rows))
        n = end - start
        ticks = np.empty(n, dtype=np.int64)
        rows = np.empty((n, self.columns), dtype=np.float32)
        first = start % cap
        head = min(n, cap - first)
        ticks[:head] = self._ticks[first : first + head]
        rows[:head] = self._values[first : first + head]
        ticks[head:] = self._ticks[: n - head]
        rows[head:] = self._values[: n - head]
        # Re-check: rows below this were in slots the writer may have refilled during the copy.
        in_flight = max(int(self._counters[0]) + 1, int(self._counters[1]))
        bad = min(n, max(0, in_flight - cap - start))
        return ticks[bad:], rows[bad:], end, start + bad - cursor

    def latest(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the newest ``n`` rows (fewer if the ring holds fewer): ``(ticks, rows)``."""
        ticks, rows, _, _ = self.read_since(max(0, self.written - n))
        keep = max(0, ticks.size - n)  # the writer may have added rows meanwhile
        return ticks[keep:], rows[keep:]

    def close(self) -> None:
        """Unmap the block in this process (the numpy views go first: they pin the mapping)."""
        self._counters = self._ticks = self._values = None
        self._shm.close()

    def unlink(self) -> None:
        """Remove the block's name (writer only); mappings already open stay valid."""
        if not self._owner:
            raise ValueError("only the writer unlinks a trace ring")
        self._shm.unlink()


@njit(cache=True)
def write_row(counters, ticks, values, tick, row):
    """Publish one row at ``tick`` into a ring's writer views (see :attr:`TraceRing.arrays`)."""
    k = np.int64(counters[0])
    slot = k % ticks.shape[0]
    ticks[slot] = tick
    values[slot, :] = row
    store_release(counters, 0, k + 1)

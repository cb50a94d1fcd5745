"""Stream a file written by an exporter, keeping it on disk no longer than the stream lives."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = ["BLOCK_BYTES", "file_blocks"]

#: Bytes per streamed block.
BLOCK_BYTES = 1 << 20


def file_blocks(write: Callable[[Path], None], suffix: str) -> Iterator[bytes]:
    """Call ``write(path)`` on a new temporary file now, then return its contents as blocks.

    The file is unlinked as soon as it is open for reading: its space is freed when the
    returned stream is exhausted, closed, or dropped (a client that disconnects), and a failed
    write leaves nothing behind.
    """
    descriptor, name = tempfile.mkstemp(prefix="loadsim-export-", suffix=suffix)
    os.close(descriptor)
    path = Path(name)
    try:
        write(path)
        handle = path.open("rb")
    finally:
        path.unlink(missing_ok=True)
    return _blocks(handle)


def _blocks(handle) -> Iterator[bytes]:
    with handle:
        while block := handle.read(BLOCK_BYTES):
            yield block

"""Full-rate exports of a stored run: CSV, MATLAB ``.mat`` (v5) and HDF5.

Each format is a writer over the run's chunks read in order (:mod:`loadsim.storage.traces`);
:func:`export_stream` gives the bytes of any format as a stream of blocks, so a one-hour run
never sits in memory as text or doubles.
"""

from __future__ import annotations

from collections.abc import Iterator

from sqlalchemy import Engine

from loadsim.exports.csvfile import csv_blocks
from loadsim.exports.h5file import write_h5
from loadsim.exports.matfile import write_mat
from loadsim.exports.spool import file_blocks
from loadsim.storage.models import Run

__all__ = ["FORMATS", "MEDIA_TYPES", "export_stream"]

#: Format name -> the media type it is served as.
MEDIA_TYPES: dict[str, str] = {
    "csv": "text/csv",
    "mat": "application/x-matlab-data",
    "h5": "application/x-hdf5",
}
FORMATS: tuple[str, ...] = tuple(MEDIA_TYPES)
_FILE_WRITERS = {"mat": write_mat, "h5": write_h5}


def export_stream(engine: Engine, run: Run, fmt: str) -> Iterator[bytes]:
    """The bytes of ``run`` exported as ``fmt`` (one of :data:`FORMATS`), block by block.

    CSV is produced as the chunks are read; MAT and HDF5 are written first to a temporary
    file (done when this returns), which is then streamed and is gone once the stream ends or
    is dropped.
    """
    if fmt == "csv":
        return csv_blocks(engine, run)
    if fmt not in _FILE_WRITERS:
        raise ValueError(f"unknown export format {fmt!r}; formats are {', '.join(FORMATS)}")
    return file_blocks(lambda path: _FILE_WRITERS[fmt](engine, run, path), suffix=f".{fmt}")

"""HDF5 export: one dataset per channel, written block by block, readable with h5py or MATLAB's ``h5read``.

Datasets ``/time_s`` (float64) and ``/<signal>`` for each of :data:`loadsim.channels.SIGNALS`
(float32, the stored precision), one value per tick, chunked and gzip-compressed, each with a
``units`` attribute. The file's attributes are the run's metadata
(:func:`loadsim.exports.metadata.run_metadata`; settings as JSON text).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np
from sqlalchemy import Engine

from loadsim.channels import SIGNALS, UNITS
from loadsim.exports.metadata import run_metadata
from loadsim.storage.models import Run
from loadsim.storage.traces import Chunk, counted_chunks

__all__ = ["H5_CHUNK_ROWS", "write_h5"]

#: Rows per HDF5 chunk (16 s at 1 kHz: 64 kB of float32 per channel).
H5_CHUNK_ROWS = 16384
_GZIP_LEVEL = 4


def _blocks(chunks: Iterator[Chunk], size: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """The chunks' ticks and rows regrouped into blocks of ``size`` rows (the last one shorter)."""
    ticks, rows, held = [], [], 0
    for chunk in chunks:
        ticks.append(chunk.first_tick + np.arange(len(chunk.rows), dtype=np.int64))
        rows.append(chunk.rows)
        held += len(chunk.rows)
        while held >= size:
            all_ticks, all_rows = np.concatenate(ticks), np.concatenate(rows)
            yield all_ticks[:size], all_rows[:size]
            ticks, rows, held = [all_ticks[size:]], [all_rows[size:]], held - size
    if held:
        yield np.concatenate(ticks), np.concatenate(rows)


def write_h5(engine: Engine, run: Run, path: Path) -> None:
    """Write the run to ``path`` as HDF5 (see the module docstring)."""
    metadata = run_metadata(engine, run)
    n, chunks = counted_chunks(engine, run.id)
    # Whole HDF5 chunks are written at once, so no chunk cache is needed (it would grow to tens of MB).
    with h5py.File(path, "w", rdcc_nbytes=0) as h5:
        h5.attrs.update(metadata)
        options = dict(
            shape=(n,), maxshape=(None,), chunks=(H5_CHUNK_ROWS,), compression="gzip", compression_opts=_GZIP_LEVEL, shuffle=True
        )
        datasets = {"time_s": h5.create_dataset("time_s", dtype=np.float64, **options)}
        datasets.update({name: h5.create_dataset(name, dtype=np.float32, **options) for name in SIGNALS})
        for name, dataset in datasets.items():
            dataset.attrs["units"] = UNITS[name]
        at = 0
        for ticks, rows in _blocks(chunks, H5_CHUNK_ROWS):
            datasets["time_s"][at : at + len(rows)] = ticks * run.period_s
            for index, name in enumerate(SIGNALS):
                datasets[name][at : at + len(rows)] = rows[:, index]
            at += len(rows)

"""HDF5 export: one dataset per channel, written chunk by chunk, readable with h5py or MATLAB's ``h5read``.

Datasets ``/time_s`` (float64) and ``/<signal>`` for each of :data:`loadsim.channels.SIGNALS`
(float32, the stored precision), one value per tick, chunked and gzip-compressed, each with a
``units`` attribute. The file's attributes are the run's metadata
(:func:`loadsim.exports.trace.run_metadata`; settings as JSON text).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
from sqlalchemy import Engine

from loadsim.channels import SIGNALS, UNITS
from loadsim.exports.trace import counted_chunks, run_metadata
from loadsim.storage.models import Run

__all__ = ["H5_CHUNK_ROWS", "write_h5"]

#: Rows per HDF5 chunk (16 s at 1 kHz: 64 kB of float32 per channel).
H5_CHUNK_ROWS = 16384
_GZIP_LEVEL = 4


def write_h5(engine: Engine, run: Run, path: Path) -> None:
    """Write the run to ``path`` as HDF5 (see the module docstring)."""
    metadata = run_metadata(engine, run)
    n, chunks = counted_chunks(engine, run.id)
    with h5py.File(path, "w") as h5:
        h5.attrs.update(metadata)
        options = dict(shape=(n,), maxshape=(None,), chunks=(H5_CHUNK_ROWS,), compression="gzip", compression_opts=_GZIP_LEVEL, shuffle=True)
        datasets = {"time_s": h5.create_dataset("time_s", dtype=np.float64, **options)}
        datasets.update({name: h5.create_dataset(name, dtype=np.float32, **options) for name in SIGNALS})
        for name, dataset in datasets.items():
            dataset.attrs["units"] = UNITS[name]
        at = 0
        for chunk in chunks:
            rows = len(chunk.rows)
            datasets["time_s"][at : at + rows] = chunk.time_s(run.period_s)
            for index, name in enumerate(SIGNALS):
                datasets[name][at : at + rows] = chunk.rows[:, index]
            at += rows

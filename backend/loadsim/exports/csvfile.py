"""CSV export: a header of channel names, then one line per tick (the ``/runs/{id}/data.csv`` format)."""

from __future__ import annotations

import io
from collections.abc import Iterator

import numpy as np
from sqlalchemy import Engine

from loadsim.channels import CHANNELS, SIGNALS
from loadsim.storage.models import Run
from loadsim.storage.traces import iter_chunks

__all__ = ["CSV_FORMATS", "csv_blocks"]

#: ``time_s`` to the microsecond, each float32 signal with the 7 significant digits it holds.
CSV_FORMATS = ["%.6f"] + ["%.7g"] * len(SIGNALS)


def csv_blocks(engine: Engine, run: Run) -> Iterator[bytes]:
    """The CSV text of every stored sample, one block per stored chunk."""
    yield (",".join(CHANNELS) + "\n").encode()
    for chunk in iter_chunks(engine, run.id):
        buffer = io.StringIO()
        np.savetxt(buffer, np.column_stack([chunk.time_s(run.period_s), chunk.rows.astype(np.float64)]), delimiter=",", fmt=CSV_FORMATS)
        yield buffer.getvalue().encode()

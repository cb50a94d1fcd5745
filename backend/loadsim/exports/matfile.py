"""MATLAB export: a MAT v5 file that ``load`` in MATLAB and :func:`scipy.io.loadmat` read.

Variables: ``time_s`` and one variable per signal of :data:`loadsim.channels.SIGNALS`, each a
double column (samples x 1); ``units``, a struct of channel name -> unit text; ``run``, a
struct of the run's metadata (:func:`loadsim.exports.metadata.run_metadata`; settings as JSON
text). Variables are written one at a time, each zlib-compressed as MATLAB's ``-v7`` does.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from scipy.io import savemat
from sqlalchemy import Engine

from loadsim.channels import CHANNELS, SIGNALS, UNITS
from loadsim.exports.metadata import run_metadata
from loadsim.storage.models import Run
from loadsim.storage.traces import load_samples

__all__ = ["MATLAB_NAME", "write_mat"]

#: A MATLAB variable or field name: a letter, then letters, digits or underscores, 63 at most.
MATLAB_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,62}")


def _checked(names) -> None:
    bad = [name for name in names if not MATLAB_NAME.fullmatch(name)]
    if bad:
        raise ValueError(f"not valid MATLAB names: {bad}")


def _put(stream, name: str, value) -> None:
    savemat(stream, {name: value}, do_compression=True, oned_as="column")


def write_mat(engine: Engine, run: Run, path: Path) -> None:
    """Write the run to ``path`` as a MAT v5 file (see the module docstring)."""
    metadata = run_metadata(engine, run)
    _checked([*CHANNELS, "units", "run", *metadata])
    ticks, rows = load_samples(engine, run.id)
    with open(path, "wb") as stream:
        # savemat on an open file writes the file header only at its start: each call appends.
        _put(stream, "time_s", ticks * run.period_s)
        del ticks
        for index, name in enumerate(SIGNALS):
            _put(stream, name, rows[:, index].astype(np.float64))
        _put(stream, "units", dict(UNITS))
        _put(stream, "run", metadata)

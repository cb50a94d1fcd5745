"""A pure delay of whole control periods: a ring of past values, compiled and allocation-free.

The I/O path between controller and plant delays the valve command and the readings by
whole periods (``io.command_delay_ticks``, ``io.measurement_delay_ticks``). Prediction, the
simulated bench and the I/O target emulator all pass their signals through this one line.

>>> line = new_line(2, 1)
>>> seen = []
>>> for k in range(4):
...     value = np.array([float(k)])
...     shift(*line, value)
...     seen.append(float(value[0]))
>>> seen  # what went in 2 shifts before: at first the zeros the line was filled with
[0.0, 0.0, 0.0, 1.0]
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from loadsim.compiled import njit

__all__ = ["DelayLine", "new_line", "fill", "shift"]


class DelayLine(NamedTuple):
    """``ticks`` rows of ``width`` values in a ring, and the ring's next row in ``head[0]``.

    The compiled functions take the two arrays (``shift(*line, values)``): from Python, plain
    arrays cost about a microsecond a call, a named tuple of them about eight.
    """

    ring: np.ndarray  # (ticks, width) float64
    head: np.ndarray  # (1,) int64


def new_line(ticks: int, width: int) -> DelayLine:
    """A line that delays vectors of ``width`` values by ``ticks`` shifts, filled with zeros."""
    if ticks < 0 or width < 1:
        raise ValueError(f"a delay line needs ticks >= 0 and width >= 1, not {ticks}, {width}")
    return DelayLine(np.zeros((ticks, width)), np.zeros(1, dtype=np.int64))


@njit(cache=True)
def fill(ring, head, values):
    """Every slot holds ``values``: the line as if they had stood still for its whole length."""
    for i in range(ring.shape[0]):
        for j in range(ring.shape[1]):
            ring[i, j] = values[j]
    head[0] = 0


@njit(cache=True)
def shift(ring, head, values):
    """Put ``values`` in and replace them, in place, by those put in ``ticks`` shifts ago
    (unchanged for a line of 0 ticks)."""
    n = ring.shape[0]
    if n == 0:
        return
    h = head[0]
    for j in range(ring.shape[1]):
        older = ring[h, j]
        ring[h, j] = values[j]
        values[j] = older
    head[0] = h + 1 if h + 1 < n else 0

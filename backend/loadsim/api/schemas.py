"""Shared helpers of the API's requests and responses."""

from __future__ import annotations

from typing import Annotated

import numpy as np
from fastapi import HTTPException, Path

__all__ = ["RowId", "decimate_minmax", "unprocessable"]

#: A database row's id in a path: what an INTEGER column holds on every back end.
RowId = Annotated[int, Path(ge=1, le=2**31 - 1)]


def decimate_minmax(values: np.ndarray, max_points: int) -> np.ndarray:
    """Indices that keep each bucket's minimum and maximum, in time order, so peaks survive."""
    n = values.size
    if n <= max_points:
        return np.arange(n)
    buckets = max(1, max_points // 2)
    edges = np.linspace(0, n, buckets + 1).astype(np.int64)
    keep = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        if hi <= lo:
            continue
        chunk = values[lo:hi]
        a, b = lo + int(np.argmin(chunk)), lo + int(np.argmax(chunk))
        keep.extend(sorted({a, b}))
    return np.asarray(keep, dtype=np.int64)


def unprocessable(loc: list, message: str) -> HTTPException:
    """A 422 naming the field (``loc``, as FastAPI's own errors do) and the reason."""
    return HTTPException(422, [{"loc": loc, "msg": message, "type": "value_error"}])

"""JSON has no infinity or NaN: the one place that turns them into null."""

import math

__all__ = ["finite_or_none"]


def finite_or_none(value):
    """``value`` with every non-finite float (in nested dicts and lists too) made None."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_none(v) for v in value]
    return value

"""Criteria on a run's metrics: metric names, their units, and grading a run against limits.

A metric is a key of a run's ``metrics`` (``rms_error_n``, ``dual_ten_bandwidth_hz``, ...) or
``gain_db_at_hz[F]`` / ``phase_deg_at_hz[F]``, the tracking response at F Hz; names, units and
which ones a criterion may use come from the metric registry. Limits are inclusive; ``equals`` compares within a tolerance. A metric
the run did not produce (None, or not finite) fails the criterion as "not measured".
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Protocol

from loadsim.analysis.metric_registry import METRICS as REGISTRY
from loadsim.analysis.metric_registry import metric
from loadsim.profiles import MAX_LOOP_RATE_HZ

__all__ = [
    "METRICS",
    "AT_HZ_METRICS",
    "MAX_AT_HZ",
    "MAX_RESPONSE_FREQUENCIES",
    "MetricName",
    "nyquist_hz",
    "nyquist_problem",
    "parse_metric",
    "unit_of",
    "frequencies_hz",
    "evaluate",
    "grade",
]

#: Scalar metrics a criterion may name (the registry's, :data:`loadsim.analysis.metric_registry.METRICS`).
METRICS = tuple(m.name for m in REGISTRY if m.criterion and not m.at_hz)
#: Metrics measured at a frequency, written ``name[F]`` with F in Hz.
AT_HZ_METRICS = tuple(m.name for m in REGISTRY if m.criterion and m.at_hz)
#: Response frequencies lie above 0 and below this, the Nyquist frequency of the fastest loop;
#: where the run's rate is known they lie below its record's own (:func:`nyquist_problem`).
MAX_AT_HZ = MAX_LOOP_RATE_HZ / 2
#: The most frequencies a run reports its response at.
MAX_RESPONSE_FREQUENCIES = 20
_AT_HZ = re.compile(r"^(\w+)\[\s*([^\]]+?)\s*\]$")


class Limits(Protocol):
    metric: str
    lower: float | None
    upper: float | None
    equals: float | None
    tolerance: float


@dataclass(frozen=True)
class MetricName:
    """A parsed metric name: the metrics key and, for a response metric, its frequency."""

    key: str
    freq_hz: float | None = None


def parse_metric(name: str) -> MetricName:
    """Parse a metric name; ValueError (saying what is known) for anything else."""
    match = _AT_HZ.match(name)
    if match and match.group(1) in AT_HZ_METRICS:
        try:
            freq_hz = float(match.group(2))
        except ValueError:
            raise ValueError(f"{name!r}: the frequency {match.group(2)!r} is not a number (Hz)") from None
        if not (math.isfinite(freq_hz) and 0 < freq_hz < MAX_AT_HZ):
            raise ValueError(f"{name!r}: the frequency must be above 0 and below {MAX_AT_HZ:g} Hz")
        return MetricName(match.group(1), freq_hz)
    if name in METRICS:
        return MetricName(name)
    known = ", ".join([*METRICS, *(f"{m}[F]" for m in AT_HZ_METRICS)])
    raise ValueError(f"unknown metric {name!r}; metrics are {known}")


def nyquist_hz(period_s: float) -> float:
    """The Nyquist frequency of a record sampled every ``period_s``: half its rate."""
    return 0.5 / period_s


def nyquist_problem(freq_hz: float, period_s: float) -> str | None:
    """Why a response at ``freq_hz`` cannot be measured from a record at ``period_s``, or None."""
    limit_hz = nyquist_hz(period_s)
    if freq_hz < limit_hz:
        return None
    return f"{freq_hz:g} Hz is not below {limit_hz:g} Hz, the Nyquist frequency of the {1 / period_s:g} Hz loop's record"


def unit_of(name: str) -> str:
    """The unit of a metric, from the registry ('' for fractions and counts)."""
    return metric(parse_metric(name).key).unit


def frequencies_hz(criteria: list[Limits]) -> tuple[float, ...]:
    """The frequencies a step's criteria need the response at, sorted, each once."""
    return tuple(sorted({f for c in criteria if (f := parse_metric(c.metric).freq_hz) is not None}))


def _value(metrics: dict | None, metric: MetricName) -> float | None:
    if metrics is None:
        return None
    value = metrics.get(metric.key)
    if metric.freq_hz is not None:
        value = value.get(f"{metric.freq_hz:g}") if isinstance(value, dict) else None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return None
    return float(value)


def _number(value: float, unit: str) -> str:
    return f"{value:.4g} {unit}".rstrip()


def _limit_text(c: Limits, unit: str) -> str:
    if c.equals is not None:
        tolerance = f" ± {_number(c.tolerance, unit)}" if c.tolerance else ""
        return f"limit == {_number(c.equals, unit)}{tolerance}"
    if c.lower is not None and c.upper is not None:
        return f"limits {_number(c.lower, unit)} .. {_number(c.upper, unit)}"
    if c.lower is not None:
        return f"limit >= {_number(c.lower, unit)}"
    return f"limit <= {_number(c.upper, unit)}"


def evaluate(criterion: Limits, metrics: dict | None) -> dict:
    """One measurement: the metric's value, unit, limits, whether it passed, and a line of text."""
    metric = parse_metric(criterion.metric)
    unit = unit_of(criterion.metric)
    value = _value(metrics, metric)
    if value is None:
        passed = False
    elif criterion.equals is not None:
        passed = abs(value - criterion.equals) <= criterion.tolerance
    else:
        passed = (criterion.lower is None or value >= criterion.lower) and (criterion.upper is None or value <= criterion.upper)
    measured = "not measured" if value is None else f"= {_number(value, unit)}"
    return {
        "metric": criterion.metric,
        "value": value,
        "unit": unit,
        "lower": criterion.lower,
        "upper": criterion.upper,
        "equals": criterion.equals,
        "passed": passed,
        "text": f"{criterion.metric} {measured}; {_limit_text(criterion, unit)}: {'PASS' if passed else 'FAIL'}",
    }


def grade(criteria: list[Limits], metrics: dict | None) -> tuple[list[dict], bool]:
    """Every criterion's measurement, and whether all of them passed."""
    measurements = [evaluate(c, metrics) for c in criteria]
    return measurements, all(m["passed"] for m in measurements)

"""What the benchmark scripts share: a median timer and the table they print."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

__all__ = ["median_s", "print_table"]


def median_s(fn: Callable[[], object], repeat: int, warmup: int = 1) -> float:
    """Median wall time of ``fn`` over ``repeat`` calls, after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def print_table(title: str, rows: list[tuple[str, str, str, str]]) -> None:
    """One aligned table: quantity, median, unit, ratio or note."""
    head = ("quantity", "median", "unit", "ratio / note")
    widths = [max(len(row[i]) for row in [head, *rows]) for i in range(3)]
    print(title)
    print(f"{head[0]:<{widths[0]}}  {head[1]:>{widths[1]}}  {head[2]:<{widths[2]}}  {head[3]}")
    print("-" * (sum(widths) + 6 + max(len(row[3]) for row in [head, *rows])))
    for name, value, unit, note in rows:
        print(f"{name:<{widths[0]}}  {value:>{widths[1]}}  {unit:<{widths[2]}}  {note}")

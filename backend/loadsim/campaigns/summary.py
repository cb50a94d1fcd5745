"""Summaries of a campaign's samples: the pass probability with its 95 % Wilson interval, the
5th, 50th and 95th percentiles of each metric, and each metric's sensitivity to each
parameter two ways: as a Spearman rank correlation (-1 .. 1, its sign the direction) and as a
variance-based (Sobol) first-order index (0 .. 1: the share of the metric's variance that the
parameter explains alone), each None where a metric or parameter does not vary. Only ``ok``
samples count: an invalid bench is no plausible bench, and a failed task measured nothing.

The first-order index S_i = Var(E[y | x_i]) / Var(y) is estimated from the Monte Carlo samples
themselves, with no special design: the samples are put in bins of x_i (equal counts of the
sorted values, about sqrt(n) bins and at most ``MAX_BINS``; a parameter with that few distinct
values, as a sizing study's grid, is grouped by value), and the share of y's variance between
the bins' means, less its sampling bias, is the index (the unbiased one-way ANOVA ratio
(SSB - (k - 1) SSW / (n - k)) / SST, clipped to 0 .. 1). Binning a smooth effect loses about
1/k^2 of it.

The total index T_i = E[Var(y | x_~i)] / Var(y) (x_i's share with its interactions) is
estimated from the same samples by pick-freeze on nearest neighbours: each sample is paired with
its nearest other sample in the other parameters (their ranks scaled to 0 .. 1, so units do not
matter), a pair that differs mainly in x_i, and T_i = mean((y - y')^2) / (2 Var(y)), clipped to
0 .. 1. The neighbours' own distance adds a little (the more so with more parameters and fewer
samples): read it as an upper estimate.

A sizing study's summary adds its designs, cheapest first, each with its cost proxy, its
margin (the least feasibility margin over the profiles, a fraction of the valve's limit speed)
and the profiles it fails, and the Pareto front of margin against cost: the designs no other
design matches in margin at a lower cost or beats in margin at no higher cost."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import rankdata

if TYPE_CHECKING:  # the summaries' statistics need no Dask
    from loadsim.campaigns.execute import CampaignRun, SampleResult

__all__ = [
    "Z_95",
    "designs",
    "first_order_index",
    "pareto",
    "percentiles",
    "profile_pass",
    "spearman",
    "summarize",
    "total_indices",
    "wilson_interval",
]

#: The standard normal's two-sided 95 % quantile.
Z_95 = 1.959963984540054
#: The fewest samples a percentile or a rank correlation is given for.
MIN_SAMPLES = 3
#: The fewest samples a first-order index is given for, and the most bins it uses.
MIN_INDEX_SAMPLES = 20
MAX_BINS = 100


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float | None, float | None]:
    """The Wilson score interval of a binomial proportion; (None, None) without trials."""
    if trials == 0:
        return None, None
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z / (1 + z * z / trials) * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials))
    return max(0.0, centre - half), min(1.0, centre + half)


def percentiles(values: np.ndarray) -> dict[str, float | None]:
    """p5, p50 and p95 of the finite values (linear interpolation)."""
    values = values[np.isfinite(values)]
    if values.size < MIN_SAMPLES:
        return {"p5": None, "p50": None, "p95": None}
    p5, p50, p95 = np.percentile(values, [5, 50, 95])
    return {"p5": float(p5), "p50": float(p50), "p95": float(p95)}


def spearman(x: np.ndarray, y: np.ndarray) -> float | None:
    """Spearman's rank correlation over the pairs where both are finite (ties share their mean rank)."""
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    if x.size < MIN_SAMPLES or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    return float(np.corrcoef(rankdata(x), rankdata(y))[0, 1])


def first_order_index(x: np.ndarray, y: np.ndarray) -> float | None:
    """The first-order Sobol index of y on x from given samples, over the pairs where both are
    finite (the binned estimator of the module's docstring); None with too few samples or no spread."""
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    n = x.size
    if n < MIN_INDEX_SAMPLES or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    bins = int(min(MAX_BINS, max(2, round(math.sqrt(n)))))
    values, groups = np.unique(x, return_inverse=True)
    if values.size > bins:  # a continuous parameter: equal-count bins of its sorted values
        groups = (rankdata(x, method="ordinal").astype(np.int64) - 1) * bins // n
    counts = np.bincount(groups)
    counts, means = counts[counts > 0], (np.bincount(groups, y) / np.maximum(counts, 1))[counts > 0]
    k = counts.size
    deviation = y - y.mean()
    total = float(deviation @ deviation)
    between = float(counts @ (means - y.mean()) ** 2)
    index = (between - (k - 1) * (total - between) / (n - k)) / total
    return min(1.0, max(0.0, index))


def total_indices(params: dict[str, np.ndarray], y: np.ndarray) -> dict[str, float | None]:
    """Each parameter's total Sobol index of y from given samples, over the samples where all are
    finite (the nearest-neighbour pick-freeze of the module's docstring); None with too few samples
    or no spread."""
    keys = list(params)
    if not keys:
        return {}
    x = np.column_stack([params[key] for key in keys])
    keep = np.isfinite(y) & np.all(np.isfinite(x), axis=1)
    x, y = x[keep], y[keep]
    n = y.size
    if n < MIN_INDEX_SAMPLES or np.ptp(y) == 0:
        return dict.fromkeys(keys)
    scaled = np.column_stack([(rankdata(column) - 1) / max(n - 1, 1) for column in x.T])
    variance = float(np.var(y))
    totals: dict[str, float | None] = {}
    for i, key in enumerate(keys):
        if np.ptp(x[:, i]) == 0:
            totals[key] = None
            continue
        others = np.delete(scaled, i, axis=1)
        if others.shape[1] == 0:  # one parameter: it explains all there is
            totals[key] = 1.0
            continue
        _, nearest = cKDTree(others).query(others, k=2)
        partner = np.where(nearest[:, 0] == np.arange(n), nearest[:, 1], nearest[:, 0])  # the nearest other sample
        totals[key] = min(1.0, max(0.0, float(np.mean((y - y[partner]) ** 2)) / (2 * variance)))
    return totals


def _column(samples: list[SampleResult], get) -> np.ndarray:
    return np.array([np.nan if (v := get(s)) is None else v for s in samples], dtype=float)


def _proportion(passed: int, trials: int) -> dict:
    lo, hi = wilson_interval(passed, trials)
    return {"passed": passed, "pass_probability": passed / trials if trials else None, "pass_probability_ci95": [lo, hi]}


def summarize(run: CampaignRun) -> dict:
    """The JSON contract of ``loadsim campaign run`` (a sizing study's adds ``designs`` and ``pareto``)."""
    ok = [s for s in run.samples if s.status == "ok"]
    names = list(dict.fromkeys(name for s in ok for name in s.metrics))
    params = run.campaign.parameter_names
    columns = {name: _column(ok, lambda s, n=name: s.metrics.get(n)) for name in names}
    values = {key: _column(ok, lambda s, k=key: s.parameters[k]) for key in params}
    summary = {
        "samples": len(run.samples),
        "valid": len(ok),
        **_proportion(sum(s.passed for s in ok), len(ok)),
        "metrics": {name: percentiles(column) for name, column in columns.items()},
        "sensitivity": {name: {key: spearman(values[key], column) for key in params} for name, column in columns.items()},
        "sensitivity_index": {name: {key: first_order_index(values[key], column) for key in params} for name, column in columns.items()},
        "sensitivity_total": {name: total_indices(values, column) for name, column in columns.items()},
        "wall_s": run.timings_s["wall_s"],
    }
    if run.campaign.sizing:
        table = designs(run)
        summary["designs"] = table
        summary["pareto"] = pareto(table)
    return summary


def designs(run: CampaignRun) -> list[dict]:
    """A sizing study's valid designs, cheapest first: index, design, cost, margin, passed, failed profiles."""
    rows = []
    for s in run.samples:
        if s.status != "ok":
            continue
        margins = [s.metrics.get(f"{label}:feasibility_margin") for label, _ in run.campaign.profiles]
        finite = [m for m in margins if m is not None]
        rows.append({
            "index": s.index, "design": s.design, "cost": s.cost, "margin": min(finite) if finite else None, "passed": s.passed,
            "failed_profiles": [label for label, passed in s.profile_passed.items() if not passed],
        })  # fmt: skip
    return sorted(rows, key=lambda row: (row["cost"], row["index"]))


def pareto(rows: list[dict]) -> list[int]:
    """Indices of the designs on the front of margin (higher is better) against cost (lower is better)."""
    front, best = [], -math.inf
    ranked = sorted((row for row in rows if row["margin"] is not None), key=lambda row: (row["cost"], -row["margin"]))
    for row in ranked:  # cheapest (then widest margin) first: on the front when it beats every cheaper one's margin
        if row["margin"] > best:
            front.append(row["index"])
            best = row["margin"]
    return front


def profile_pass(run: CampaignRun) -> dict[str, dict]:
    """Per profile: samples that passed it, its pass probability and the interval."""
    ok = [s for s in run.samples if s.status == "ok"]
    return {label: _proportion(sum(s.profile_passed[label] for s in ok), len(ok)) for label, _ in run.campaign.profiles}

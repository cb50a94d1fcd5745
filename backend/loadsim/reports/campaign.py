"""A campaign's report sections, from its stored row and samples: what it is, its specification,
the pass probability of each profile, the metrics' percentiles, the sensitivities and, for the
metrics its criteria grade, histograms (bin counts) and a scatter matrix of the parameters
against them (at most ``MAX_SCATTER_POINTS`` samples, so a 100 000-sample study's report stays a
few MB); a sizing study's designs and its Pareto front of margin against cost.

The criteria's metrics are the graded ones (``PROFILE:METRIC`` for every profile); a sizing
study's feasibility margin is always among them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from loadsim.reports.page import Fragment, figure, json_block, paragraph, plot_layout, table
from loadsim.storage.models import CampaignRow, CampaignSample

__all__ = ["HISTOGRAM_BINS", "MAX_SCATTER_POINTS", "campaign_sections", "graded_metrics"]

#: Bins of a graded metric's histogram.
HISTOGRAM_BINS = 40
#: Graded samples the scatter matrix shows at most (beyond: an evenly spaced subset).
MAX_SCATTER_POINTS = 2000

_GRADED = ("pass", "fail")
_COLOURS = {"pass": "seagreen", "fail": "firebrick"}


def graded_metrics(spec: dict, names: Iterable[str]) -> list[str]:
    """Of the ``PROFILE:METRIC`` names, those whose metric a criterion grades (a sizing study's margin too), in order."""
    graded = {criterion["metric"] for criterion in spec.get("criteria", [])}
    if spec.get("sizing") is not None:
        graded.add("feasibility_margin")
    return [name for name in names if name.rsplit(":", 1)[-1] in graded]


def _overview(row: CampaignRow) -> Fragment:
    rows = [
        ("campaign", row.id), ("name", row.name), ("kind", row.kind), ("state", row.state),
        ("samples", f"{row.samples_done} of {row.samples_total}"), ("started by", row.created_by_name),
        ("created at", row.created_at), ("started at", row.started_at), ("ended at", row.ended_at),
    ]  # fmt: skip
    if row.error:
        rows.append(("error", row.error))
    return Fragment("Campaign", table(rows))


def _summary_fragments(summary: dict) -> list[Fragment]:
    totals = [
        ("samples", summary["samples"]), ("valid", summary["valid"]), ("passed", summary["passed"]),
        ("pass probability", summary["pass_probability"]), ("95 % interval", summary["pass_probability_ci95"]),
        ("stopped", summary.get("stopped")), ("workers", summary.get("workers")), ("wall time (s)", summary["wall_s"]),
    ]  # fmt: skip
    if (cluster := summary.get("cluster")) is not None:  # the console's cluster: its start is not in the wall time
        totals += [("Dask scheduler", cluster["scheduler"]), ("cluster start (s)", "reused" if cluster["reused"] else cluster["start_s"])]
    profiles = summary.get("profiles", {})
    rows = [(label, p["passed"], p["pass_probability"], *p["pass_probability_ci95"]) for label, p in profiles.items()]
    bars = [
        {
            "type": "bar", "x": list(profiles), "y": [p["pass_probability"] for p in profiles.values()], "name": "pass probability",
            "error_y": {"type": "data", "symmetric": False,
                        "array": [None if p["pass_probability"] is None else p["pass_probability_ci95"][1] - p["pass_probability"] for p in profiles.values()],
                        "arrayminus": [None if p["pass_probability"] is None else p["pass_probability"] - p["pass_probability_ci95"][0] for p in profiles.values()]},
        }
    ]  # fmt: skip
    metrics = [(name, m["p5"], m["p50"], m["p95"]) for name, m in summary["metrics"].items()]
    return [
        Fragment("Summary", table(totals)),
        Fragment(
            "Pass probability per profile",
            table(rows, header=("profile", "passed", "pass probability", "95 % low", "95 % high"))
            + figure("campaign-pass", bars, plot_layout("profile", "pass probability", yaxis={"range": [0, 1]})),
        ),
        Fragment("Metrics", table(metrics, header=("metric", "p5", "p50", "p95"))),
    ]


def _sensitivity(summary: dict, graded: list[str]) -> Fragment:
    sensitivity, index = summary["sensitivity"], summary.get("sensitivity_index", {})
    params = list(next(iter(sensitivity.values()), {}))
    rho_rows = [(name, *(sensitivity[name][key] for key in params)) for name in sensitivity]
    total = summary.get("sensitivity_total", {})
    index_rows = [(name, *(index[name][key] for key in params)) for name in index]
    total_rows = [(name, *(total[name][key] for key in params)) for name in total]
    rho_bars = [{"type": "bar", "name": name, "x": params, "y": [sensitivity[name][key] for key in params]} for name in graded]
    index_bars = [{"type": "bar", "name": name, "x": params, "y": [index[name][key] for key in params]} for name in graded if name in index]
    rho_layout = plot_layout("parameter", "Spearman rank correlation", barmode="group", yaxis={"range": [-1, 1]})
    index_layout = plot_layout("parameter", "first-order index (share of variance)", barmode="group", yaxis={"range": [0, 1]})
    return Fragment(
        "Sensitivity (rank correlation of each metric with each parameter; first-order and total variance-based indices)",
        (figure("campaign-sensitivity", rho_bars, rho_layout) if rho_bars else "")
        + table(rho_rows, header=("metric", *params))
        + (figure("campaign-sensitivity-index", index_bars, index_layout) if index_bars else "")
        + paragraph(
            "The first-order index is the share of a metric's variance that one parameter explains alone, estimated "
            "from the samples by binning the parameter (none from too few graded samples)."
        )
        + table(index_rows, header=("metric", *params))
        + paragraph("The total index adds the parameter's interactions (nearest-neighbour pick-freeze on the samples; an upper estimate).")
        + table(total_rows, header=("metric", *params)),
    )


def _histogram(name: str, values: np.ndarray, verdicts: np.ndarray) -> list[dict]:
    """Passes and failures of one metric as stacked bars over shared bins (counts, not samples)."""
    finite = np.isfinite(values)
    if not finite.any():
        return []
    edges = np.histogram_bin_edges(values[finite], bins=HISTOGRAM_BINS)
    centres, widths = ((edges[:-1] + edges[1:]) / 2).tolist(), np.diff(edges).tolist()
    traces = []
    for verdict, colour in _COLOURS.items():
        counts, _ = np.histogram(values[finite & (verdicts == verdict)], bins=edges)
        traces.append({"type": "bar", "name": verdict, "x": centres, "y": counts.tolist(), "width": widths, "marker": {"color": colour}})
    return traces


def _distributions(row: CampaignRow, samples: Iterable[CampaignSample], graded: list[str], params: list[str]) -> list[Fragment]:
    """Histograms of each graded metric (passes and failures stacked, over every graded sample,
    as bin counts) and the scatter matrix (every graded sample up to ``MAX_SCATTER_POINTS``, else
    an evenly spaced subset of them, said so)."""
    stride = max(1, math.ceil(row.samples_done / MAX_SCATTER_POINTS))
    verdicts: list[str] = []
    values: list[list[float]] = []
    shown: list[CampaignSample] = []
    for sample in samples:
        if sample.verdict not in _GRADED:
            continue
        if len(verdicts) % stride == 0:
            shown.append(sample)
        verdicts.append(sample.verdict)
        values.append([math.nan if (v := sample.metrics.get(name)) is None else v for name in graded])
    if not verdicts or not graded:
        return [Fragment("Distributions", paragraph("No sample was graded."))]
    columns, verdict_of = np.array(values, dtype=float).reshape(len(verdicts), len(graded)), np.array(verdicts)
    histograms = "".join(
        figure(
            f"campaign-histogram-{number}",
            _histogram(name, columns[:, number], verdict_of),
            plot_layout(name, "samples", barmode="stack", bargap=0),
        )
        for number, name in enumerate(graded)
    )
    dimensions = [{"label": key, "values": [s.parameters.get(key) for s in shown]} for key in params]
    dimensions += [{"label": name, "values": [s.metrics.get(name) for s in shown]} for name in graded]
    splom = {
        "type": "splom", "dimensions": dimensions, "showupperhalf": False, "text": [s.design or f"sample {s.index}" for s in shown],
        "marker": {"size": 5, "color": [_COLOURS[s.verdict] for s in shown]},
    }  # fmt: skip
    side_px = max(380, 130 * len(dimensions))
    matrix = figure("campaign-splom", [splom], {"margin": {"l": 90, "r": 20, "t": 30, "b": 90}, "dragmode": "select"}, height_px=side_px)
    if len(shown) < len(verdicts):
        matrix = paragraph(f"{len(shown)} of the {len(verdicts)} graded samples are shown: every {stride}th, in index order.") + matrix
    return [
        Fragment(f"Histograms of the graded metrics ({len(verdicts)} graded samples)", histograms),
        Fragment("Parameters against the graded metrics (green: pass, red: fail)", matrix),
    ]


def _designs(summary: dict) -> Fragment:
    designs, front = summary["designs"], set(summary["pareto"])
    rows = [
        (d["design"], d["cost"], d["margin"], "PASS" if d["passed"] else "FAIL", ", ".join(d["failed_profiles"]), "yes" if d["index"] in front else "")
        for d in designs
    ]  # fmt: skip
    on_front = sorted((d for d in designs if d["index"] in front), key=lambda d: d["cost"])
    traces = [
        {"type": "scatter", "mode": "markers", "name": "designs", "x": [d["cost"] for d in designs], "y": [d["margin"] for d in designs],
         "text": [d["design"] for d in designs], "marker": {"color": [_COLOURS["pass" if d["passed"] else "fail"] for d in designs], "size": 8}},
        {"type": "scatter", "mode": "lines+markers", "name": "Pareto front", "x": [d["cost"] for d in on_front], "y": [d["margin"] for d in on_front],
         "text": [d["design"] for d in on_front], "line": {"color": "royalblue"}, "marker": {"size": 12, "symbol": "circle-open"}},
    ]  # fmt: skip
    return Fragment(
        "Designs (cheapest first) and the Pareto front",
        table(rows, header=("design", "cost", "margin", "verdict", "failed profiles", "on the front"))
        + figure("campaign-pareto", traces, plot_layout("cost proxy", "least feasibility margin")),
    )


def campaign_sections(row: CampaignRow, samples: Iterable[CampaignSample]) -> list[Fragment]:
    """The sections of a campaign's report; ``samples`` its stored samples in index order."""
    sections = [_overview(row), Fragment("Specification", json_block(row.spec, "Campaign specification (JSON)"))]
    summary = row.summary
    if summary is None:
        return [*sections, Fragment("Summary", paragraph(f"The campaign is {row.state}: it has no summary yet."))]
    graded = graded_metrics(row.spec, summary["metrics"])
    params = list(next(iter(summary["sensitivity"].values()), {}))
    sections += _summary_fragments(summary)
    sections.append(_sensitivity(summary, graded))
    sections += _distributions(row, samples, graded, params)
    if "designs" in summary:
        sections.append(_designs(summary))
    return sections

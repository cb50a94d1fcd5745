"""A campaign's report sections, from its stored row and samples: what it is, its specification,
the pass probability of each profile, the metrics' percentiles, the sensitivities and, for the
metrics its criteria grade, histograms and a scatter matrix of the parameters against them; a
sizing study's designs and its Pareto front of margin against cost.

The criteria's metrics are the graded ones (``PROFILE:METRIC`` for every profile); a sizing
study's feasibility margin is always among them.
"""

from __future__ import annotations

from collections.abc import Iterable

from loadsim.reports.page import Fragment, figure, json_block, paragraph, table
from loadsim.storage.models import CampaignRow, CampaignSample

__all__ = ["campaign_sections", "graded_metrics"]

_GRADED = ("pass", "fail")
_COLOURS = {"pass": "seagreen", "fail": "firebrick"}


def graded_metrics(spec: dict, names: Iterable[str]) -> list[str]:
    """Of the ``PROFILE:METRIC`` names, those whose metric a criterion grades (a sizing study's margin too), in order."""
    graded = {criterion["metric"] for criterion in spec.get("criteria", [])}
    if spec.get("sizing") is not None:
        graded.add("feasibility_margin")
    return [name for name in names if name.rsplit(":", 1)[-1] in graded]


def _layout(x_title: str, y_title: str, **extra) -> dict:
    return {
        "margin": {"l": 70, "r": 20, "t": 30, "b": 60},
        "xaxis": {"title": {"text": x_title}},
        "yaxis": {"title": {"text": y_title}},
        "legend": {"orientation": "h", "y": -0.25},
        **extra,
    }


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
            + figure("campaign-pass", bars, _layout("profile", "pass probability", yaxis={"range": [0, 1]})),
        ),
        Fragment("Metrics", table(metrics, header=("metric", "p5", "p50", "p95"))),
    ]


def _sensitivity(summary: dict, graded: list[str]) -> Fragment:
    sensitivity = summary["sensitivity"]
    params = list(next(iter(sensitivity.values()), {}))
    rows = [(name, *(sensitivity[name][key] for key in params)) for name in sensitivity]
    bars = [{"type": "bar", "name": name, "x": params, "y": [sensitivity[name][key] for key in params]} for name in graded]
    layout = _layout("parameter", "Spearman rank correlation", barmode="group", yaxis={"range": [-1, 1]})
    return Fragment(
        "Sensitivity (rank correlation of each metric with each parameter)",
        (figure("campaign-sensitivity", bars, layout) if bars else "") + table(rows, header=("metric", *params)),
    )


def _distributions(samples: list[CampaignSample], graded: list[str], params: list[str]) -> list[Fragment]:
    """Histograms of each graded metric (passes and failures stacked) and the scatter matrix."""
    ok = [s for s in samples if s.verdict in _GRADED]
    if not ok or not graded:
        return [Fragment("Distributions", paragraph("No sample was graded."))]
    histograms = ""
    for number, name in enumerate(graded):
        traces = [
            {"type": "histogram", "name": verdict, "x": [s.metrics.get(name) for s in ok if s.verdict == verdict], "marker": {"color": colour}}
            for verdict, colour in _COLOURS.items()
        ]  # fmt: skip
        histograms += figure(f"campaign-histogram-{number}", traces, _layout(name, "samples", barmode="stack"))
    dimensions = [{"label": key, "values": [s.parameters.get(key) for s in ok]} for key in params]
    dimensions += [{"label": name, "values": [s.metrics.get(name) for s in ok]} for name in graded]
    splom = {
        "type": "splom", "dimensions": dimensions, "showupperhalf": False, "text": [s.design or f"sample {s.index}" for s in ok],
        "marker": {"size": 5, "color": [_COLOURS[s.verdict] for s in ok]},
    }  # fmt: skip
    side_px = max(380, 130 * len(dimensions))
    matrix = figure("campaign-splom", [splom], {"margin": {"l": 90, "r": 20, "t": 30, "b": 90}, "dragmode": "select"}, height_px=side_px)
    return [
        Fragment("Histograms of the graded metrics", histograms),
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
        + figure("campaign-pareto", traces, _layout("cost proxy", "least feasibility margin")),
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
    sections += _distributions(list(samples), graded, params)
    if "designs" in summary:
        sections.append(_designs(summary))
    return sections

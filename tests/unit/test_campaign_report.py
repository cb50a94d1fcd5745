"""The campaign report's service on a migrated database: a campaign not yet ended has a page that
says it has no summary, an unknown one is NotFound; the graded metrics are the criteria's (a
sizing study's margin too); a 100 000-sample report's size is bounded. Finished campaigns' reports
drawn in a browser: tests/browser/test_campaigns_page.py."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from loadsim.reports import campaign_sections, render_page
from loadsim.reports.campaign import HISTOGRAM_BINS, MAX_SCATTER_POINTS, graded_metrics
from loadsim.server.errors import NotFound
from loadsim.server.reports import campaign_report
from loadsim.storage.db import session_factory
from loadsim.storage.models import CampaignRow, CampaignSample

SPEC = {"name": "live <study>", "criteria": [{"metric": "rms_error_n", "upper": 160}]}


def test_a_live_campaign_has_a_page_without_a_summary_and_an_unknown_one_is_not_found(migrated_engine):
    sessions = session_factory(migrated_engine)
    with sessions.begin() as session:
        row = CampaignRow(name="live <study>", kind="monte_carlo", spec=SPEC, state="running", samples_total=10, samples_done=3)
        session.add(row)
        session.flush()
        campaign_id = row.id
    with sessions() as session:
        filename, page = campaign_report(session, campaign_id)
        with pytest.raises(NotFound):
            campaign_report(session, campaign_id + 1)
    assert filename == f"campaign-{campaign_id}-report.html"
    assert "<title>Campaign live &lt;study&gt;: running</title>" in page and "<study>" not in page  # escaped
    assert "The campaign is running: it has no summary yet." in page and "3 of 10" in page
    assert '<script type="application/json" data-figure-for' not in page  # no plots without a summary


def test_the_graded_metrics_are_the_criteria_and_a_sizing_studys_margin():
    names = ["a:rms_error_n", "a:feasibility_margin", "a:max_error_n", "b:rms_error_n"]
    assert graded_metrics(SPEC, names) == ["a:rms_error_n", "b:rms_error_n"]
    assert graded_metrics({**SPEC, "sizing": {}}, names) == ["a:rms_error_n", "a:feasibility_margin", "b:rms_error_n"]


def _synthetic(samples: int) -> tuple[CampaignRow, list[CampaignSample]]:
    """A finished Monte Carlo campaign of ``samples`` graded samples over two parameters, one profile and two metrics."""
    rng = np.random.default_rng(3)
    supply, flow = rng.uniform(11.4, 12.6, samples), rng.uniform(22.5, 27.5, samples)
    margin = (supply - 12) / 12 + (flow - 25) / 25 + rng.normal(0, 0.01, samples)
    rows = [
        CampaignSample(index=i, seed=i, parameters={"supply.pressure_mpa": s, "valve.rated_flow_l_min": f}, verdict="pass" if m >= 0 else "fail",
                       reason="", metrics={"p:feasibility_margin": m, "p:rms_error_n": 100 - 500 * m}, profile_passed={"p": bool(m >= 0)})
        for i, (s, f, m) in enumerate(zip(supply.tolist(), flow.tolist(), margin.tolist()))
    ]  # fmt: skip
    passed = int((margin >= 0).sum())
    per_param = {"supply.pressure_mpa": 0.5, "valve.rated_flow_l_min": 0.5}
    metrics = {name: {"p5": 0.0, "p50": 0.0, "p95": 0.0} for name in ("p:feasibility_margin", "p:rms_error_n")}
    summary = {
        "samples": samples, "valid": samples, "passed": passed, "pass_probability": passed / samples, "pass_probability_ci95": [0.4, 0.6],
        "metrics": metrics, "sensitivity": dict.fromkeys(metrics, per_param), "sensitivity_index": dict.fromkeys(metrics, per_param),
        "wall_s": 1.0, "profiles": {"p": {"passed": passed, "pass_probability": passed / samples, "pass_probability_ci95": [0.4, 0.6]}},
    }  # fmt: skip
    spec = {"name": "big", "criteria": [{"metric": "feasibility_margin", "lower": 0}, {"metric": "rms_error_n", "upper": 160}]}
    row = CampaignRow(
        id=1, name="big", kind="monte_carlo", spec=spec, state="done", samples_total=samples, samples_done=samples, summary=summary
    )
    return row, rows


def _figures(page: str) -> dict[str, dict]:
    found = re.findall(r'<script type="application/json" data-figure-for="([^"]+)">(.*?)</script>', page, re.S)
    return {name: json.loads(text) for name, text in found}


def test_a_100k_sample_report_embeds_bin_counts_and_a_down_sampled_scatter():
    """Every graded sample is counted in the histograms, the scatter matrix shows MAX_SCATTER_POINTS
    of them and says so, and the figures' JSON stays under 400 kB (0.23 MB; when it embedded every
    sample: 15.0 MB, a 19.8 MB page where it is now 5.0 MB, plotly.js's 4.8 MB included)."""
    row, samples = _synthetic(100_000)
    page = render_page("Campaign big: done", campaign_sections(row, samples))
    figures = _figures(page)
    for number in (0, 1):
        traces = figures[f"campaign-histogram-{number}"]["data"]
        assert [t["name"] for t in traces] == ["pass", "fail"] and len(traces[0]["x"]) == HISTOGRAM_BINS
        assert sum(sum(t["y"]) for t in traces) == 100_000
        assert sum(traces[0]["y"]) == row.summary["passed"]
    dimensions = figures["campaign-splom"]["data"][0]["dimensions"]
    assert {len(d["values"]) for d in dimensions} == {MAX_SCATTER_POINTS}
    assert dimensions[0]["values"][:2] == [samples[0].parameters["supply.pressure_mpa"], samples[50].parameters["supply.pressure_mpa"]]
    assert "2000 of the 100000 graded samples are shown: every 50th, in index order." in page
    figure_bytes = sum(len(text) for text in re.findall(r'data-figure-for="[^"]+">(.*?)</script>', page, re.S))
    assert figure_bytes < 400_000, figure_bytes
    small_row, few = _synthetic(300)
    small_page = render_page("Campaign big: done", campaign_sections(small_row, few))
    assert {len(d["values"]) for d in _figures(small_page)["campaign-splom"]["data"][0]["dimensions"]} == {300}
    assert "graded samples are shown" not in small_page

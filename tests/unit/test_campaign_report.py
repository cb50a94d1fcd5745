"""The campaign report's service on a migrated database: a campaign not yet ended has a page that
says it has no summary, an unknown one is NotFound; the graded metrics are the criteria's (a
sizing study's margin too). Finished campaigns' reports: tests/browser/test_campaigns_page.py."""

from __future__ import annotations

import pytest

from loadsim.reports.campaign import graded_metrics
from loadsim.server.errors import NotFound
from loadsim.server.reports import campaign_report
from loadsim.storage.db import session_factory
from loadsim.storage.models import CampaignRow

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

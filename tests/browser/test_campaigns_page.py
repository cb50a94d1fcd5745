"""The campaigns view against a real ``loadsim serve``: a small Monte Carlo study started from the
page, followed from the stream, read (histogram, sensitivity bars, parameters against the metric,
pass probability per profile); a small sizing study started over REST, which a viewer's page
learns of from the stream, with its designs table and Pareto plot; a bad
specification's 422 naming the field; the campaign report (CSP, its plots drawn offline).

Each study starts a local Dask cluster of its own (several seconds). Saves docs/screenshots/campaigns.png.
"""

from __future__ import annotations

import json
import re

import pytest

from loadsim.api.context import REPORT_CSP
from tests.browser.journey import log_in
from tests.campaign_specs import PROFILE, small_sizing

SAMPLES = 8
SIZING = small_sizing("browser sizing")
ENDED = re.compile(r"^(done|cancelled|failed|interrupted): ")
STUDY_TIMEOUT_MS = 180_000


def _plot(page, plot_id: str) -> list[dict]:
    """The traces plotly holds for a plot of the page."""
    return page.evaluate(f"() => JSON.parse(JSON.stringify(document.getElementById('{plot_id}').data || []))")


def _start(page, spec: dict) -> None:
    page.get_by_label("Specification (JSON; profiles by library key)").fill(json.dumps(spec, ensure_ascii=False, indent=2))
    page.get_by_role("button", name="Start campaign").click()


def _wait_ended(page) -> str:
    status = page.locator("#campaign-status")
    status.filter(has_text=ENDED).wait_for(timeout=STUDY_TIMEOUT_MS)
    page.locator("#campaign-results").wait_for(state="visible")
    return status.inner_text()


def _report_figures(browser, page_html: bytes, tmp_path) -> tuple[dict[str, list[dict]], int, list[str]]:
    """The report opened from a file with every other request blocked: its figures' JSON, the plots drawn, script errors."""
    report = tmp_path / "campaign-report.html"
    report.write_bytes(page_html)
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    blocked, errors = [], []
    context.route("**/*", lambda r: r.continue_() if r.request.url == report.as_uri() else (blocked.append(r.request.url), r.abort()))
    page = context.new_page()
    page.on("pageerror", lambda error: errors.append(str(error)))
    try:
        page.goto(report.as_uri())
        count = page.evaluate("() => document.querySelectorAll('script[data-figure-for]').length")
        page.wait_for_function(f"document.querySelectorAll('.js-plotly-plot').length === {count}", timeout=30_000)
        figures = page.evaluate(
            "() => Object.fromEntries([...document.querySelectorAll('script[data-figure-for]')].map(s => [s.dataset.figureFor, JSON.parse(s.textContent).data]))"
        )
    finally:
        context.close()
    assert blocked == []
    return figures, count, errors


def test_a_monte_carlo_study_runs_from_the_page_and_reports(new_page, make_user, admin, browser, screenshots, tmp_path):
    username, password = make_user("operator")
    page = new_page()
    log_in(page, username, password)
    page.get_by_role("button", name="Campaigns", exact=True).click()
    spec = json.loads(page.get_by_label("Specification (JSON; profiles by library key)").input_value())  # the page's example
    assert spec["profiles"] == [PROFILE] and spec["samples"] > 0
    spec = {**spec, "name": "browser tolerance", "samples": SAMPLES}
    _start(page, spec)

    # Progress from the stream's jobs: the job's message while its cluster starts, then the samples.
    page.locator("#campaign-status").filter(has_text=re.compile(r"^(queued|running): ")).wait_for()
    assert re.search(r"#/campaigns/\d+$", page.url)
    status = _wait_ended(page)
    assert status.startswith(f"done: {SAMPLES}/{SAMPLES} samples"), status
    campaign_id = int(page.url.rsplit("/", 1)[1])
    campaign = admin.get(f"/campaigns/{campaign_id}").json()
    summary = campaign["summary"]
    row = page.locator(f"#campaigns-table tr[data-id='{campaign_id}']")
    assert row.locator("td").nth(2).inner_text() == "done" and f"{SAMPLES}/{SAMPLES}" in row.locator("td").nth(3).inner_text()
    assert float(row.locator("td").nth(4).inner_text()) == pytest.approx(summary["pass_probability"], abs=5e-3)

    graded = summary["valid"]
    assert graded > 0
    criteria = [f"{PROFILE}:{c['metric']}" for c in spec["criteria"]]
    graded_metrics = [name for name in summary["metrics"] if name in criteria]  # in the summary's order
    assert sorted(graded_metrics) == sorted(criteria)
    metric = page.get_by_label("Metric", exact=True)
    assert metric.input_value() == graded_metrics[0]  # the first metric a criterion grades
    page.wait_for_function("() => (document.getElementById('campaign-scatter').data || []).length > 0")
    page.screenshot(path=str(screenshots / "campaigns.png"), full_page=True)
    chosen = graded_metrics[1]
    metric.select_option(chosen)
    page.wait_for_function(f"() => document.getElementById('campaign-histogram').layout.xaxis.title.text === '{chosen}'")
    histogram = _plot(page, "campaign-histogram")
    values = sorted(x for trace in histogram for x in trace["x"])
    samples = admin.get(f"/campaigns/{campaign_id}/samples", params={"limit": 100}).json()["samples"]
    assert values == sorted(s["metrics"][chosen] for s in samples if s["verdict"] in ("pass", "fail"))
    sensitivity, index = _plot(page, "campaign-sensitivity")
    assert sensitivity["x"] == index["x"] == list(spec["parameters"])
    assert sensitivity["y"] == [summary["sensitivity"][chosen][key] for key in spec["parameters"]]
    assert index["name"].startswith("first-order index") and index["y"] == [
        summary["sensitivity_index"][chosen][key] for key in spec["parameters"]
    ]
    scatter = _plot(page, "campaign-scatter")
    assert [t["name"] for t in scatter] == list(spec["parameters"]) and all(len(t["x"]) == len(t["y"]) == graded for t in scatter)
    passing = _plot(page, "campaign-pass")[0]
    assert passing["x"] == [PROFILE] and passing["y"] == [summary["profiles"][PROFILE]["pass_probability"]]
    profiles = page.get_by_role("table", name="Pass probability per profile")
    assert profiles.locator("tbody tr").count() == 2  # all profiles, then each one
    assert page.get_by_role("link", name="Samples (CSV)").get_attribute("href") == f"/api/v1/campaigns/{campaign_id}/samples.csv"
    assert page.get_by_role("link", name="Samples (Parquet)").get_attribute("href") == f"/api/v1/campaigns/{campaign_id}/samples.parquet"
    assert page.get_by_role("link", name="Report (HTML)").get_attribute("href") == f"/api/v1/campaigns/{campaign_id}/report"

    # The report: served with the report CSP, the specification and the plots with the stored data.
    response = admin.get(f"/campaigns/{campaign_id}/report")
    assert response.status_code == 200 and response.headers["content-security-policy"] == REPORT_CSP
    assert f'filename="campaign-{campaign_id}-report.html"' in response.headers["content-disposition"]
    assert "Campaign browser tolerance: done" in response.text and "Campaign specification (JSON)" in response.text
    figures, drawn, errors = _report_figures(browser, response.content, tmp_path)
    assert errors == [] and drawn == len(figures) >= 5
    assert figures["campaign-pass"][0]["y"] == passing["y"]
    histograms = [traces for name, traces in figures.items() if name.startswith("campaign-histogram-")]
    assert len(histograms) == 2 and all(
        sum(sum(t["y"]) for t in traces) == graded for traces in histograms
    )  # one per graded metric, as bin counts
    dimensions = figures["campaign-splom"][0]["dimensions"]
    assert [d["label"] for d in dimensions] == [*spec["parameters"], *graded_metrics]
    assert {len(d["values"]) for d in dimensions} == {graded}
    assert admin.get("/campaigns/999999/report").status_code == 404


def test_a_sizing_study_started_elsewhere_shows_its_designs_and_pareto_front(new_page, make_user, admin, browser, tmp_path):
    username, password = make_user("viewer")
    page = new_page()
    log_in(page, username, password)
    page.goto("/#/campaigns")
    page.get_by_role("table", name="Campaigns").wait_for()
    started = admin.post("/campaigns", json=SIZING)  # over REST: the page learns of it from the stream
    assert started.status_code == 202, started.text
    campaign_id = started.json()["id"]
    page.get_by_role("link", name=f"{campaign_id} {SIZING['name']}").click()
    assert _wait_ended(page).startswith("done: 4/4 samples")
    assert page.url.endswith(f"#/campaigns/{campaign_id}")
    summary = admin.get(f"/campaigns/{campaign_id}").json()["summary"]
    designs = page.get_by_role("table", name="Designs")
    designs.wait_for()
    cells = [row.locator("td").all_inner_texts() for row in designs.locator("tbody tr").all()]
    assert [c[0] for c in cells] == [d["design"] for d in summary["designs"]]  # cheapest first
    assert [c[3] for c in cells] == ["pass" if d["passed"] else "fail" for d in summary["designs"]]
    front = set(summary["pareto"])
    assert [c[5] == "yes" for c in cells] == [d["index"] in front for d in summary["designs"]]
    everything, pareto = _plot(page, "campaign-pareto")
    assert everything["x"] == [d["cost"] for d in summary["designs"]] and everything["y"] == [d["margin"] for d in summary["designs"]]
    assert len(pareto["x"]) == len(front) >= 1 and pareto["name"] == "Pareto front"

    report = admin.get(f"/campaigns/{campaign_id}/report")
    figures, drawn, errors = _report_figures(browser, report.content, tmp_path)
    assert errors == [] and drawn == len(figures)
    assert [len(t["x"]) for t in figures["campaign-pareto"]] == [4, len(front)]
    assert all(d["design"] in report.text for d in summary["designs"])


def test_a_bad_specification_shows_the_field_the_server_names(new_page, make_user):
    username, password = make_user("operator")
    page = new_page()
    log_in(page, username, password)
    page.goto("/#/campaigns")
    errors = page.get_by_role("list", name="Specification errors")
    page.get_by_label("Specification (JSON; profiles by library key)").fill("{ not json")
    page.get_by_role("button", name="Start campaign").click()
    errors.filter(has_text="not valid JSON").wait_for()
    _start(page, {**SIZING, "profiles": [PROFILE, "thesis/no-such-profile"]})
    errors.filter(has_text="profiles → 1: ").wait_for()
    page.locator("#message").filter(has_text="Start campaign: failed (422)").wait_for()
    _start(page, {**SIZING, "criteria": []})
    errors.filter(has_text="criteria: List should have at least 1 item").wait_for()
    assert page.get_by_label("Specification (JSON; profiles by library key)").get_attribute("aria-invalid") == "true"


def test_a_campaign_is_cancelled_from_its_page_keeping_what_finished(new_page, make_user, admin):
    username, password = make_user("operator")
    page = new_page()
    log_in(page, username, password)
    page.goto("/#/campaigns")
    page.wait_for_function("() => document.getElementById('campaign-spec').value !== ''")  # the example
    spec = json.loads(page.get_by_label("Specification (JSON; profiles by library key)").input_value())
    _start(page, {**spec, "name": "browser cancelled", "samples": 2000})
    page.locator("#campaign-status").filter(has_text=re.compile(r"^(queued|running): ")).wait_for()
    page.get_by_role("button", name="Cancel campaign").click()
    page.locator("#message").filter(has_text="Cancel asked").wait_for()
    page.locator("#campaign-status").filter(has_text=re.compile(r"^cancelled: \d+/2000 samples")).wait_for(timeout=STUDY_TIMEOUT_MS)
    assert page.get_by_role("button", name="Cancel campaign").is_disabled()
    campaign = admin.get(f"/campaigns/{int(page.url.rsplit('/', 1)[1])}").json()
    assert campaign["state"] == "cancelled" and campaign["samples_done"] < 2000
    assert page.locator("#campaign-status").inner_text().startswith(f"cancelled: {campaign['samples_done']}/2000")

"""The Plans page: write a plan in the editor (the API's 422 shown next to it), save it, start
it, continue after its pause, and follow it to a verdict with each step's measurements; the
header's Abort ends a plan that is executing."""

from __future__ import annotations

import json
import warnings

from tests.api.live import short_profile, unique, wait_until
from tests.browser.journey import HOST_STARVED, log_in, settle_idle, wait_state


def plan(name: str, second_limit_n: float) -> dict:
    """Two 2 s sines; the second waits for the operator and its rms limit is ``second_limit_n``."""
    return {
        "name": name,
        "on_failure": "continue",
        "steps": [
            {"name": "Sine 1 kN", "profile": short_profile(2.0, 1000.0, name="plan step 1"), "criteria": [{"metric": "rms_error_n", "upper": 1000}, {"metric": "saturated_fraction", "equals": 0}]},
            {
                "name": "Sine 1.5 kN", "profile": short_profile(2.0, 1500.0, name="plan step 2"), "pause_before": True,
                "pause_message": "Check the test article", "criteria": [{"metric": "rms_error_n", "upper": second_limit_n}],
            },
        ],
    }  # fmt: skip


def starved(execution: dict) -> bool:
    """A step's run tripped because the host starved the worker (not the console's doing)."""
    return any(
        step["state"] == "error" and any(cause in step["message"] for cause in (*HOST_STARVED, "late ticks")) for step in execution["steps"]
    )


def open_plans(page) -> None:
    page.get_by_role("button", name="Plans", exact=True).click()
    page.get_by_label("Plan (JSON)").wait_for()


def test_a_plan_from_the_editor_to_its_verdict(new_page, make_user, admin, screenshots, tmp_path):
    username, password = make_user("operator")
    page = new_page()
    log_in(page, username, password)
    open_plans(page)
    page.get_by_role("button", name="New plan").click()
    editor = page.get_by_label("Plan (JSON)")
    assert json.loads(editor.input_value())["steps"], "New plan fills the editor with a plan to start from"

    # Not JSON, then a plan the API refuses: the reasons are shown next to the editor.
    editor.fill("{ not json")
    page.get_by_role("button", name="Save plan").click()
    errors = page.get_by_role("list", name="Plan errors")
    errors.get_by_text("not valid JSON").wait_for()
    name = unique("browser plan")
    bad = plan(name, 0.001)
    bad["steps"][1]["criteria"][0]["metric"] = "rms_speed_of_light"
    editor.fill(json.dumps(bad, indent=2))
    page.get_by_role("button", name="Save plan").click()
    errors.get_by_text("steps → 1 → criteria → 0 → metric").wait_for()
    assert "422" in page.locator("#message").inner_text()
    assert editor.get_attribute("aria-invalid") == "true"
    assert name not in [p["name"] for p in admin.get("/plans").json()], "a refused plan was stored"

    # Save: version 1 in the list; save again: version 2.
    editor.fill(json.dumps(plan(name, 0.001), indent=2))
    page.get_by_role("button", name="Save plan").click()
    page.locator("#message").filter(has_text="version 1 saved").wait_for()
    assert errors.locator("li").count() == 0
    page.get_by_role("button", name="Save plan").click()
    page.locator("#message").filter(has_text="version 2 saved").wait_for()
    page.get_by_label("Test plans").get_by_text(f"{name} (v2)").wait_for(state="attached")

    # Start: step 1 runs, step 2 waits for Continue; the header shows the plan. (A run the
    # host starved into a late-tick trip is the host's doing: then the plan is started again.)
    steps = page.get_by_role("table", name="Plan steps")
    for attempt in range(1, 4):
        settle_idle(page)
        open_plans(page)
        page.get_by_role("button", name="Start plan").click()
        execution = page.get_by_role("region", name="Plan execution")
        page.locator("#execution[data-state='running'], #execution[data-state='paused']").wait_for()
        page.locator("#hdr-plan").filter(has_text=name).wait_for()
        page.get_by_role("button", name="Continue").wait_for(timeout=90_000)
        assert "Check the test article" in execution.inner_text()
        assert "Check the test article" in page.locator("#hdr-plan").inner_text()
        page.get_by_role("button", name="Continue").click()
        page.locator("#execution-verdict[data-verdict='fail'], #execution-verdict[data-verdict='pass']").wait_for(timeout=90_000)
        execution_id = int(page.evaluate("() => document.getElementById('execution-report').getAttribute('href').split('/').at(-2)"))
        stored = admin.get(f"/executions/{execution_id}").json()
        if not starved(stored) or attempt == 3:
            break
        warnings.warn(f"attempt {attempt}: a step's run tripped on late ticks (host overloaded); the plan again", stacklevel=1)

    # The verdict: step 1 passed, step 2 failed on its rms limit, with the measured value.
    assert page.locator("#execution-verdict").get_attribute("data-verdict") == "fail"
    rows = steps.locator("tbody tr")
    assert [rows.nth(i).get_attribute("data-state") for i in range(rows.count())] == ["passed", "failed"]
    assert rows.nth(0).locator("li[data-passed='true']").count() == 2
    failing = rows.nth(1).locator("li[data-passed='false']")
    assert failing.count() == 1
    assert "rms_error_n" in failing.inner_text() and "FAIL" in failing.inner_text()
    assert stored["verdict"] == "fail" and stored["steps"][1]["measurements"][0]["text"] == failing.inner_text()
    assert page.get_by_role("link", name="Download report").get_attribute("href") == f"/api/v1/executions/{execution_id}/report"
    with page.expect_download() as download_info:
        page.get_by_role("link", name="Download report").click()
    report = tmp_path / "execution.html"
    download_info.value.save_as(report)
    reader = new_page()
    reader.goto(report.as_uri())  # offline: the page holds plotly.js and its data
    reader.wait_for_function("document.querySelectorAll('.js-plotly-plot').length >= 2 * 6", timeout=30_000)
    assert "Verdict" in reader.locator("h2").all_inner_texts() and "fail" in reader.locator("section").first.inner_text()
    for run in (step["run_id"] for step in stored["steps"]):
        assert reader.locator(f"[id='{run}-force'] .scatterlayer .trace").count() == 2
    page.get_by_role("table", name="Plan executions").get_by_role("link", name=f"Open execution {execution_id} of {name}").wait_for()
    assert page.locator("#hdr-plan").get_attribute("data-state") in ("failed", "none")
    page.screenshot(path=str(screenshots / "plans.png"), full_page=True)

    # A step's run opens in the Runs view.
    run_id = stored["steps"][0]["run_id"]
    rows.nth(0).get_by_role("link", name=f"Open run {run_id[:8]} of step 1").click()
    page.locator("#run-title").filter(has_text=run_id[:8]).wait_for()


def test_the_header_abort_ends_an_executing_plan(new_page, make_user, admin):
    username, password = make_user("operator")
    page = new_page()
    log_in(page, username, password)
    body = plan(unique("browser plan abort"), 1000)
    body["steps"][0]["profile"] = short_profile(30.0, 1000.0, name="plan long step")
    created = admin.post("/plans", json=body)
    assert created.status_code == 201, created.text
    settle_idle(page)
    open_plans(page)
    page.get_by_label("Test plans").select_option(label=f"{body['name']} (v1)")
    page.get_by_role("button", name="Start plan").click()
    page.locator("#hdr-plan").filter(has_text="step 1/2").wait_for()
    wait_state(page, ("running",), 30)
    page.get_by_role("button", name="Abort", exact=True).first.click()
    page.locator("#execution[data-state='aborted']").wait_for(timeout=30_000)
    execution_id = page.evaluate("() => document.getElementById('execution-report').getAttribute('href').split('/').at(-2)")
    stored = wait_until(
        lambda: (e := admin.get(f"/executions/{execution_id}").json())["state"] == "aborted" and e, 10, what="the execution to be aborted"
    )
    assert [s["state"] for s in stored["steps"]] == ["aborted", "skipped"], stored["steps"]
    settle_idle(page)  # a trip a starved host left behind is reset first
    assert page.locator("#hdr-lease").inner_text() == "free"

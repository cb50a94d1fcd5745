"""The browser console end to end: an operator's run from login to CSV, a viewer watching it.

Drives Debian's chromium against a real ``loadsim serve``; saves a screenshot of every view
to docs/screenshots/.
"""

from __future__ import annotations

import csv
import re

from playwright.sync_api import expect

from tests.browser.journey import FORCE_PEAK, FRAMES, PROFILE, bench_state, log_in, settle_idle, start_run, wait_state


def test_root_redirects_to_the_console_and_plotly_is_served_locally(new_page, live, screenshots):
    page = new_page()
    page.goto("/")
    assert page.url.endswith("/console/")
    page.get_by_role("button", name="Log in").wait_for()
    page.screenshot(path=str(screenshots / "login.png"))
    assert page.evaluate("typeof Plotly") == "object"
    assert page.request.get("/static/plotly.min.js").ok


def test_wrong_password_is_refused(new_page):
    page = new_page()
    page.goto("/")
    page.get_by_label("Username", exact=True).fill("admin")
    page.get_by_label("Password", exact=True).fill("not-the-password")
    page.get_by_role("button", name="Log in").click()
    page.locator("#login-error").filter(has_text="Login failed").wait_for()
    expect(page.locator("#console")).to_be_hidden()


def test_operator_runs_a_profile_while_a_viewer_watches(new_page, make_user, screenshots, tmp_path):
    operator, operator_pw = make_user("operator")
    viewer, viewer_pw = make_user("viewer")
    page = new_page()
    log_in(page, operator, operator_pw)
    for label in ("Take control", "Release control", "Arm", "Start run", "Stop", "Reset"):
        expect(page.get_by_role("button", name=label, exact=True)).to_be_visible()
    assert page.get_by_role("button", name="Abort", exact=True).count() == 2  # header and bench view
    expect(page.get_by_role("switch", name="Reference feedforward")).to_be_visible()
    expect(page.get_by_role("switch", name="Disturbance feedforward")).to_be_visible()
    settle_idle(page)  # a trip a starved host left behind is reset first

    # Take control: the header names the lease holder.
    page.get_by_role("button", name="Take control").click()
    page.locator("#hdr-lease").filter(has_text=operator).wait_for()

    # The feedforward switches change the controller (PUT /bench/controller) and back.
    switch = page.get_by_role("switch", name="Reference feedforward")
    assert switch.is_checked()
    switch.click()
    page.locator("#message").filter(has_text="Reference feedforward: done").wait_for()
    assert not switch.is_checked()
    page.wait_for_timeout(2500)  # the frames since show the worker's new setting
    assert not switch.is_checked()
    switch.click()
    page.locator("#message").filter(has_text="Reference feedforward: done").wait_for()
    assert switch.is_checked()

    # Profiles: feasibility and prediction of a thesis profile.
    page.get_by_role("button", name="Profiles", exact=True).click()
    page.get_by_label("Profile library").select_option(label=PROFILE)
    page.get_by_role("button", name="Check feasibility").click()
    page.wait_for_function(
        "() => { const d = document.getElementById('plot-locus').data; return d && d.length === 4 && d[2].x.length > 100 && d[0].x.length > 10; }"
    )
    assert page.locator("#check-summary").inner_text().startswith("Feasible")
    page.get_by_role("button", name="Predict").click()
    page.get_by_role("table", name="Predicted metrics").get_by_text("rms_error_n").wait_for(timeout=60_000)
    page.wait_for_function("() => { const d = document.getElementById('plot-predict').data; return d && d[1].x.length > 100; }")
    page.screenshot(path=str(screenshots / "profiles.png"), full_page=True)

    # A viewer, in a second browser context, is watching before the run starts.
    watcher = new_page()
    log_in(watcher, viewer, viewer_pw)
    watcher.wait_for_function(f"() => ({FRAMES})() > 0", timeout=10_000)

    # Bench: start the run, watch the live force trace grow.
    page.get_by_role("button", name="Bench", exact=True).click()
    page.get_by_label("Profile", exact=True).select_option(label=PROFILE)
    start_run(page)
    page.wait_for_function(f"() => ({FORCE_PEAK})() > 2000", timeout=10_000)  # the 3 kN sine, live
    assert bench_state(page) == "running", page.locator("#hdr-trip").inner_text()

    # The viewer sees the same run live, and its request for control is refused.
    assert bench_state(watcher) == "running", watcher.locator("#hdr-trip").inner_text()
    watcher.wait_for_function(f"() => ({FORCE_PEAK})() > 2000", timeout=5_000)
    watcher.get_by_role("button", name="Take control").click()
    watcher.locator("#message").filter(has_text="403").wait_for()
    assert "Take control" in watcher.locator("#message").inner_text()
    assert operator in watcher.locator("#hdr-lease").inner_text()
    page.screenshot(path=str(screenshots / "bench-running.png"))
    watcher.screenshot(path=str(screenshots / "bench-viewer.png"))

    # The run ends; the header returns to idle.
    wait_state(page, ("idle",), 60)

    # Runs: the run is done; open it and download its CSV.
    page.get_by_role("button", name="Runs", exact=True).click()
    row = page.locator("#runs-table tbody tr").filter(has_text=PROFILE).first
    row.wait_for()
    assert row.get_attribute("data-state") == "done", row.inner_text()
    row.get_by_role("link").click()
    page.get_by_role("table", name="Run metrics").get_by_text("rms_error_n").wait_for()
    page.wait_for_function("() => { const d = document.getElementById('plot-run').data; return d && d[1].x.length > 100; }")
    samples = int(row.locator("td").nth(4).inner_text())
    with page.expect_download() as download_info:
        page.get_by_role("link", name="Download CSV").click()
    target = tmp_path / "run.csv"
    download_info.value.save_as(target)
    with target.open(newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0][:3] == ["time_s", "force_ref_n", "force_n"]
    assert len(rows) - 1 == samples
    assert 10_000 <= samples <= 20_000, samples
    assert re.fullmatch(r"[0-9.]+", rows[1][0])
    page.screenshot(path=str(screenshots / "runs.png"), full_page=True)

    page.get_by_role("button", name="Bench", exact=True).click()
    page.get_by_role("button", name="Release control").click()
    page.locator("#hdr-lease").filter(has_text="free").wait_for()

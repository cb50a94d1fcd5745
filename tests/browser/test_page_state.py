"""The page's state and addresses: deep links that survive a login and a reload, back and
forward between views, a header that follows the bench from the stream's frames alone (no
GET /bench polling), live signals of an idle bench, the trip announced to screen readers,
and a preselected profile the feasibility check accepts."""

from __future__ import annotations

import pytest
from playwright.sync_api import expect

from tests.api.live import settle, short_profile, unique, wait_run_final, wait_until
from tests.browser.journey import log_in, wait_state

BENCH_GET = "/api/v1/bench"
POINTS = "(id) => { const p = document.getElementById(id); return p.data ? p.data.map((t) => t.x.length) : []; }"
FILLED = f"(id) => {{ const n = ({POINTS})(id); return n.length > 0 && n.every((k) => k > 20); }}"  # every trace has samples
LATEST_X = "(id) => Array.from(document.getElementById(id).data[0].x)"  # times before the latest sample


@pytest.fixture(scope="module")
def executed(admin) -> dict:
    """A one-step plan executed to its end over REST: the execution and its step's run."""
    settle(admin)
    plan = admin.post(
        "/plans",
        json={
            "name": unique("deep link plan"),
            "steps": [{"name": "short sine", "profile": short_profile(1.0), "criteria": [{"metric": "rms_error_n", "upper": 500}]}],
        },
    )
    assert plan.status_code == 201, plan.text
    started = admin.post(f"/plans/{plan.json()['id']}/executions", json={"version": None})
    assert started.status_code == 201, started.text
    execution_id = started.json()["id"]

    def ended():
        body = admin.get(f"/executions/{execution_id}").json()
        return body if body["state"] not in ("running", "paused") else None

    execution = wait_until(ended, 120, interval_s=0.3, what="the execution to end")
    run_id = execution["steps"][0]["run_id"]
    assert run_id, execution
    settle(admin)
    return {"execution": execution, "run": wait_run_final(admin, run_id)}


def test_deep_links_open_after_login_and_survive_a_reload(new_page, make_user, executed):
    username, password = make_user("viewer")
    run, execution = executed["run"], executed["execution"]
    page = new_page()
    page.goto(f"/console/#/runs/{run['id']}")  # opened with the address, before logging in
    page.get_by_label("Username", exact=True).fill(username)
    page.get_by_label("Password", exact=True).fill(password)
    page.get_by_role("button", name="Log in").click()
    title = page.locator("#run-title")
    title.filter(has_text=run["id"][:8]).wait_for()
    expect(page.get_by_role("region", name="Runs")).to_be_visible()
    expect(page.get_by_role("region", name="Bench")).to_be_hidden()
    assert page.locator("nav [aria-current='page']").inner_text() == "Runs"
    page.reload()
    title.filter(has_text=run["id"][:8]).wait_for()
    expect(page.get_by_role("region", name="Run detail")).to_be_visible()

    # An execution: its steps, verdict and report link; its step links to the run's page.
    page.goto(f"/console/#/executions/{execution['id']}")
    page.locator("#execution-title").filter(has_text=f"execution #{execution['id']}").wait_for()
    expect(page.get_by_role("region", name="Plans")).to_be_visible()
    verdict = page.locator("#execution-verdict")
    assert verdict.inner_text() == f"Verdict: {execution['verdict'].upper()}"
    assert page.get_by_role("link", name="Download report").get_attribute("href") == f"/api/v1/executions/{execution['id']}/report"
    page.reload()
    page.locator("#execution-title").filter(has_text=f"execution #{execution['id']}").wait_for()
    page.get_by_role("link", name=f"Open run {run['id'][:8]} of step 1").click()
    title.filter(has_text=run["id"][:8]).wait_for()
    assert page.url.endswith(f"#/runs/{run['id']}")

    # Back and forward walk the history of views and objects.
    page.get_by_role("button", name="Design", exact=True).click()
    page.get_by_role("region", name="Design").wait_for()
    page.go_back()
    title.filter(has_text=run["id"][:8]).wait_for()
    expect(page.get_by_role("region", name="Runs")).to_be_visible()
    expect(page.get_by_role("region", name="Design")).to_be_hidden()
    page.go_back()
    page.locator("#execution-title").filter(has_text=f"execution #{execution['id']}").wait_for()
    expect(page.get_by_role("region", name="Plans")).to_be_visible()
    expect(page.get_by_role("region", name="Runs")).to_be_hidden()
    page.go_forward()
    assert page.url.endswith(f"#/runs/{run['id']}")
    page.get_by_role("region", name="Runs").wait_for()
    page.go_forward()
    page.get_by_role("region", name="Design").wait_for()
    assert page.locator("nav [aria-current='page']").inner_text() == "Design"


def test_the_header_follows_the_bench_from_frames_alone_and_the_idle_bench_is_live(new_page, make_user, admin):
    settle(admin)
    profile = admin.post("/profiles", json=short_profile(2.0, name=unique("frames alone")))
    assert profile.status_code == 201, profile.text
    username, password = make_user("operator")
    page = new_page()
    bench_gets: list[str] = []
    page.on(
        "request", lambda request: bench_gets.append(request.url) if request.method == "GET" and request.url.endswith(BENCH_GET) else None
    )
    log_in(page, username, password)
    wait_state(page, ("idle",), 30)

    # Idle, no run: the live plots get the bench's signals all the same, and keep getting them.
    page.wait_for_function(f"() => ({FILLED})('plot-pressure')", timeout=15_000)
    page.wait_for_function(f"() => ({FILLED})('plot-force')", timeout=5_000)
    before = {plot: page.evaluate(LATEST_X, plot) for plot in ("plot-pressure", "plot-force")}
    page.wait_for_timeout(2000)  # the window (min/max decimated to a bounded length) moves on with new samples
    after = {plot: page.evaluate(LATEST_X, plot) for plot in ("plot-pressure", "plot-force")}
    assert all(after[plot] != before[plot] for plot in before), "the idle signals stopped"
    pressure = page.evaluate("() => Array.from(document.getElementById('plot-pressure').data[0].y)")
    assert min(pressure) > 0, "chamber A's pressure of the idle bench"
    assert page.locator("#live-time").inner_text() == "–", "no run: no run time"

    # No polling: over 5 s idle the page asks nothing of GET /bench ...
    asked = len(bench_gets)
    page.wait_for_timeout(5000)
    assert len(bench_gets) == asked, bench_gets[asked:]

    # ... and the header follows take control, arm, disarm, a run and its end from frames.
    page.get_by_role("button", name="Take control").click()
    page.locator("#hdr-lease").filter(has_text=username).wait_for()
    page.get_by_role("button", name="Arm", exact=True).click()
    wait_state(page, ("armed",), 10)
    page.get_by_role("button", name="Disarm").click()
    wait_state(page, ("idle",), 10)
    page.get_by_label("Profile", exact=True).select_option(label=profile.json()["name"])
    page.get_by_role("button", name="Start run").click()
    wait_state(page, ("running",), 10)
    run_link = page.wait_for_function("() => { const a = document.querySelector('#hdr-run a'); return a && a.getAttribute('href'); }")
    run_id = run_link.json_value().removeprefix("#/runs/")  # the header links to the run
    wait_state(page, ("idle",), 30)
    page.locator("#hdr-run").filter(has_text="none").wait_for()
    page.get_by_role("button", name="Release control").click()
    page.locator("#hdr-lease").filter(has_text="free").wait_for()
    assert len(bench_gets) == asked, f"GET /bench during the session: {bench_gets[asked:]}"
    assert wait_run_final(admin, run_id)["state"] in ("done", "tripped")


def test_a_trip_is_announced_to_screen_readers(new_page, make_user, admin):
    settle(admin)
    username, password = make_user("viewer")
    page = new_page()
    log_in(page, username, password)
    alert = page.locator("#trip-alert")
    assert alert.get_attribute("role") == "alert" and alert.inner_text() == ""
    assert admin.post("/bench/lease").status_code == 200
    try:
        started = admin.post("/runs", json={"profile": short_profile(2.0, 2000.0), "limits": {"force_limit_n": 300}})
        assert started.status_code == 201, started.text
        wait_state(page, ("tripped",), 20)
        run = wait_run_final(admin, started.json()["id"])
        cause = run["trip_cause"]["cause"]
        page.get_by_role("alert").filter(has_text=f"Bench tripped: {cause}").wait_for()
        assert run["trip_cause"]["message"] in alert.inner_text()
    finally:
        admin.delete("/bench/lease")
        settle(admin)
    page.locator("#hdr-trip").filter(has_text="ok").wait_for()
    assert alert.inner_text() == "", "a cleared trip leaves the alert empty"


def test_the_preselected_profile_passes_the_feasibility_check(new_page, make_user, admin):
    username, password = make_user("viewer")
    page = new_page()
    log_in(page, username, password)
    choice = page.get_by_label("Profile", exact=True)
    page.wait_for_function("() => document.getElementById('run-profile').value !== ''")
    profile_id = int(choice.input_value())
    # The page walks the list in its order, past open-loop profiles and those the check refuses.
    candidates = [p for p in admin.get("/profiles").json() if p["body"]["mode"] != "open_loop"]
    skipped = []
    for candidate in candidates:
        if admin.post(f"/profiles/{candidate['id']}/check").json()["feasible"]:
            break
        skipped.append(candidate["id"])
    assert profile_id == candidate["id"] and profile_id not in skipped, (profile_id, candidate["name"], skipped)
    assert admin.post(f"/profiles/{profile_id}/check").json()["feasible"] is True

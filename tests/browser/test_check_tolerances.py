"""The Profiles view's check with tolerances against a real ``loadsim serve``: with a shipped
campaign's name in Tolerances the Check panel says on what fraction of plausible benches the
profile is feasible (the API's answer) and plots what matters most; empty, it shows the plain
check alone; a bad name is refused with the field's reason."""

from __future__ import annotations

from playwright.sync_api import expect

from loadsim.profiles import load_profile
from tests.browser.journey import log_in
from tests.conftest import REPO

EDGE = "Loading 6 kN at 1 Hz"
TOLERANCE_PLOT = "() => { const d = document.getElementById('plot-tolerance').data; return d && d.length === 2 && d[0].x.length === 3; }"


def test_the_check_panel_shows_the_feasible_fraction_on_plausible_benches(new_page, make_user, admin):
    username, password = make_user("viewer")
    page = new_page()
    log_in(page, username, password)
    page.get_by_role("button", name="Profiles", exact=True).click()
    page.get_by_label("Profile library").select_option(label=EDGE)
    page.get_by_label("Tolerances").fill("thesis-tolerance")
    page.get_by_role("button", name="Check feasibility").click()
    figure = page.get_by_label("Feasibility on plausible benches")
    expect(figure).to_be_visible(timeout=60_000)
    page.wait_for_function(TOLERANCE_PLOT)
    profile = load_profile(REPO / "profiles" / "thesis" / "loading-6kn-1hz.yaml").model_dump(mode="json")
    expected = admin.post("/profiles/check", json={"profile": profile, "tolerances": {"campaign": "thesis-tolerance"}}).json()["tolerance"]
    percent = f"{100 * expected['feasible_fraction']:.3g}"
    text = figure.inner_text()
    assert text.startswith(f"Feasible on {percent} % of 300 plausible benches (95 % CI "), text
    assert text.endswith(f"the parameter that matters most: {expected['most_important']}")
    assert 0 < expected["feasible_fraction"] < 1
    bars = page.evaluate("() => JSON.parse(JSON.stringify(document.getElementById('plot-tolerance').data))")
    assert bars[0]["y"] == [expected["sensitivity_index"][key] for key in expected["parameters"]]

    page.get_by_label("Tolerances").fill("")
    page.get_by_role("button", name="Check feasibility").click()
    expect(figure).to_be_hidden()
    expect(page.locator("#check-summary")).to_contain_text("Feasible")

    page.get_by_label("Tolerances").fill("no-such-study")
    page.get_by_role("button", name="Check feasibility").click()
    expect(page.locator("#message")).to_contain_text("no shipped campaign 'no-such-study'")


def test_a_check_on_more_than_300_benches_follows_its_job_to_the_answer(new_page, make_user, admin):
    """Above the request's 300 benches the panel starts the check as a job, shows its progress and then the job's answer."""
    username, password = make_user("operator")
    page = new_page()
    log_in(page, username, password)
    page.get_by_role("button", name="Profiles", exact=True).click()
    page.get_by_label("Profile library").select_option(label=EDGE)
    page.get_by_label("Tolerances").fill('{"campaign": "thesis-tolerance", "samples": 600}')
    page.get_by_role("button", name="Check feasibility").click()
    figure = page.get_by_label("Feasibility on plausible benches")
    expect(figure).to_contain_text("of 600 plausible benches", timeout=600_000)  # the cluster starts at nice 19 on a shared machine
    page.wait_for_function(TOLERANCE_PLOT)
    expect(page.locator("#check-summary")).to_contain_text("Feasible")
    job = next(j for j in admin.get("/jobs").json() if j["kind"] == "tolerance_check" and j["owner"] == username)
    assert job["state"] == "done", job
    result = job["result"]
    percent = f"{100 * result['feasible_fraction']:.3g}"
    assert figure.inner_text().startswith(f"Feasible on {percent} % of 600 plausible benches (95 % CI "), figure.inner_text()
    assert float(figure.get_attribute("data-fraction")) == result["feasible_fraction"]

"""The header's Abort works whenever the valve is on, an armed bench included; Disarm closes it;
the header's Close valve closes it at once during a run, aborting the run.

Drives Debian's chromium against a real ``loadsim serve``.
"""

from __future__ import annotations

from playwright.sync_api import expect

from tests.api.live import audit_entries, settle, short_profile, unique, wait_run_final
from tests.browser.journey import log_in, settle_idle, start_run, wait_state


def _arm(page) -> None:
    page.get_by_role("button", name="Arm", exact=True).click()
    wait_state(page, ("armed",), 10)
    page.locator("#hdr-state").filter(has_text="armed (valve on)").wait_for()


def test_the_header_abort_and_disarm_close_the_valve_of_an_armed_bench(new_page, make_user):
    operator, password = make_user("operator")
    page = new_page()
    log_in(page, operator, password)
    settle_idle(page)
    page.get_by_role("button", name="Bench", exact=True).click()
    page.get_by_role("button", name="Take control").click()
    page.locator("#hdr-lease").filter(has_text=operator).wait_for()

    _arm(page)
    page.locator("#hdr-abort").click()
    page.locator("#message").filter(has_text="Abort: done").wait_for()
    wait_state(page, ("idle",), 10)
    page.locator("#hdr-state").filter(has_text="idle").wait_for()
    assert "valve on" not in page.locator("#hdr-state").inner_text()

    _arm(page)
    page.get_by_role("button", name="Disarm", exact=True).click()
    page.locator("#message").filter(has_text="Disarm: done").wait_for()
    wait_state(page, ("idle",), 10)
    assert "valve on" not in page.locator("#hdr-state").inner_text()

    page.get_by_role("button", name="Release control").click()
    page.locator("#hdr-lease").filter(has_text="free").wait_for()


def test_the_header_close_valve_closes_it_at_once_and_aborts_the_run(new_page, make_user, admin, live):
    settle(admin)
    long_profile = short_profile(60.0, 2000.0, name=unique("close valve 60 s"))  # outlasts the test
    assert admin.post("/profiles", json=long_profile).status_code == 201
    operator, password = make_user("operator")
    page = new_page()
    log_in(page, operator, password)
    close = page.get_by_role("button", name="Close valve", exact=True)
    expect(close).to_be_disabled()  # the valve is off
    page.get_by_role("button", name="Bench", exact=True).click()
    page.get_by_role("button", name="Take control").click()
    page.locator("#hdr-lease").filter(has_text=operator).wait_for()
    page.get_by_label("Profile", exact=True).select_option(label=long_profile["name"])
    start_run(page)
    run_id = page.locator("#hdr-run a").get_attribute("href").removeprefix("#/runs/")
    expect(close).to_be_enabled()

    close.click()
    page.locator("#message").filter(has_text="Close valve: done").wait_for()
    wait_state(page, ("idle",), 10)  # no unload ramp: the valve closes at once
    assert "valve on" not in page.locator("#hdr-state").inner_text()
    expect(close).to_be_disabled()
    bench = admin.get("/bench").json()
    assert bench["state"] == "idle" and bench["valve_enabled"] is False, bench
    run = wait_run_final(admin, run_id, 30)
    assert run["state"] == "aborted" and run["duration_s"] < 30, run
    assert [e.username for e in audit_entries(live, "bench_valve_off", "")].count(operator) == 1

    page.get_by_role("button", name="Release control").click()
    page.locator("#hdr-lease").filter(has_text="free").wait_for()

"""The header's Abort works whenever the valve is on, an armed bench included; Disarm closes it.

Drives Debian's chromium against a real ``loadsim serve``.
"""

from __future__ import annotations

from tests.browser.journey import log_in, settle_idle, wait_state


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

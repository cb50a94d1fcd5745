"""The compensate view against a real ``loadsim serve``: a drive iteration of a stored profile started
from the page, followed from the stream, the error per repeat, the target against the last kept
force and the drive against the target plotted, the final figures and the report; a bad request's
422 beside the form; a cancel from the page keeps the repeats done.

Saves docs/screenshots/compensate.png.
"""

from __future__ import annotations

import re

import pytest

from tests.api.live import settle
from tests.api.test_drives import chirp
from tests.browser.journey import log_in


def _plot(page, plot_id: str) -> list[dict]:
    """The traces plotly holds for a plot of the page."""
    return page.evaluate(f"() => JSON.parse(JSON.stringify(document.getElementById('{plot_id}').data || []))")


def test_the_compensate_view_learns_a_drive_and_plots_it(new_page, make_user, admin, screenshots):
    settle(admin)
    made = admin.post("/profiles", json=chirp("browser drive chirp"))
    assert made.status_code == 201, made.text
    profile_id = made.json()["id"]
    too_much = admin.post("/profiles", json=chirp("browser drive, too much", amplitude=9000)).json()["id"]
    long_chirp = admin.post("/profiles", json=chirp("browser drive chirp, cancelled", duration_s=30)).json()["id"]
    username, password = make_user("operator")
    page = new_page()
    log_in(page, username, password)
    page.get_by_role("button", name="Compensate", exact=True).click()

    page.get_by_label("Profile to compensate").select_option(str(too_much))  # compensation cannot beat the valve
    page.get_by_role("button", name="Start iteration").click()
    page.get_by_role("list", name="Request errors").filter(has_text="profile_id: “browser drive, too much” saturates the valve").wait_for()

    page.get_by_label("Profile to compensate").select_option(str(profile_id))
    page.get_by_label("Repeats after the first, at most").fill("3")
    page.get_by_role("button", name="Start iteration").click()
    status = page.locator("#compensate-status")
    status.filter(has_text="browser drive chirp (v1): done").wait_for(timeout=120_000)
    assert page.locator("#compensate-progress").evaluate("p => p.value") == 1
    page.get_by_role("table", name="Final figures").wait_for()

    (drive,) = [d for d in admin.get("/drives", params={"profile_id": profile_id}).json()]
    (bars,) = _plot(page, "compensate-error")
    assert bars["y"] == [h["rms_error_n"] for h in drive["history"]] and len(bars["y"]) == 4
    assert bars["y"][-1] < bars["y"][0] / 10
    page.wait_for_function(
        "document.getElementById('compensate-drive').data && document.getElementById('compensate-drive').data.length === 2"
    )
    target, force = _plot(page, "compensate-force")
    assert (target["name"], force["name"]) == ("target", "force (last kept repeat)")
    assert max(target["y"]) == pytest.approx(1500, rel=0.01) and len(target["x"]) == len(force["y"]) > 500
    assert max(abs(t - f) for t, f in zip(target["y"], force["y"], strict=True)) <= drive["final"]["max_abs_error_n"] + 0.01
    _, shown_drive = _plot(page, "compensate-drive")
    assert shown_drive["name"] == "drive" and max(abs(d - t) for d, t in zip(shown_drive["y"], target["y"], strict=True)) > 10
    rows = {
        r.locator("td").first.inner_text(): r.locator("td").nth(1).inner_text() for r in page.locator("#compensate-final tbody tr").all()
    }
    assert float(rows["rms error (N)"]) == pytest.approx(drive["final"]["rms_error_n"], rel=1e-3)
    assert float(rows["drive's own saturation margin"]) == pytest.approx(drive["final"]["drive_saturation"]["min_margin"], abs=1e-3)
    page.screenshot(path=str(screenshots / "compensate.png"), full_page=True)

    with page.context.expect_page() as opened:
        page.get_by_role("link", name="Open drive report").click()
    report = opened.value
    report.wait_for_load_state()
    assert report.title() == "Drive iteration of browser drive chirp (v1): done"
    count = report.evaluate("() => document.querySelectorAll('script[data-figure-for]').length")
    assert count == 7  # error per repeat, the learnt response (magnitude, phase, coherence), force, error and drive in time
    report.wait_for_function(
        f"document.querySelectorAll('.js-plotly-plot').length === {count}", timeout=30_000
    )  # drawn by its own plotly.js
    report.close()

    # A long iteration cancelled from the page: the repeats done stay. Noise-free, the error falls repeat
    # after repeat, so it is still going when the cancel comes (with sensor noise it may end by itself
    # within a few repeats once its gain has been halved to its least).
    page.get_by_label("Profile to compensate").select_option(str(long_chirp))
    page.get_by_label("Repeats after the first, at most").fill("50")
    page.get_by_role("button", name="Start iteration").click()
    status.filter(has_text=re.compile(r"running, ([2-9]|\d\d) of at most 51 repeats")).wait_for(timeout=60_000)
    page.get_by_role("button", name="Cancel iteration").click()
    status.filter(has_text=": cancelled").wait_for(timeout=60_000)
    latest = admin.get("/drives", params={"profile_id": long_chirp}).json()[0]
    assert latest["state"] == "cancelled" and 2 <= len(latest["history"]) < 51 and latest["final"]["stopped"] == "cancelled"
    assert page.get_by_role("button", name="Cancel iteration").is_disabled()

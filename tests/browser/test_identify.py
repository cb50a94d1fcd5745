"""The identify view: a fit of bench parameters to stored runs, followed, validated and accepted.

Drives Debian's chromium against a real ``loadsim serve``; saves docs/screenshots/identify.png.
"""

from __future__ import annotations

import pytest

from loadsim.physics.bench import load_bench
from tests.api.live import CHIRP_5S, settle, wait_run_final
from tests.browser.journey import log_in

KEYS = ("valve.bandwidth_hz", "spring.stiffness_n_per_mm")


def _run_done(http) -> str:
    started = http.post("/runs", json={"profile": CHIRP_5S})
    assert started.status_code == 201, started.text
    assert wait_run_final(http, started.json()["id"], 60)["state"] == "done"
    return started.json()["id"]


def _rows(table) -> dict[str, list[str]]:
    return {row.locator("td").first.inner_text(): row.locator("td").all_inner_texts()[1:] for row in table.locator("tbody tr").all()}


def test_the_identify_view_fits_validates_and_accepts(new_page, make_user, admin, screenshots):
    settle(admin)
    assert admin.post("/bench/lease").status_code == 200
    fitted, unused = [_run_done(admin), _run_done(admin)], _run_done(admin)
    assert admin.delete("/bench/lease").status_code == 204
    username, password = make_user("admin")
    page = new_page()
    log_in(page, username, password)
    page.get_by_role("button", name="Identify", exact=True).click()

    page.get_by_label("Runs to fit").select_option(fitted)
    for key in KEYS:
        page.get_by_label(key, exact=True).check()
    page.get_by_role("button", name="Start fit").click()
    page.locator("#identify-status").filter(has_text=": done").wait_for(timeout=240_000)
    assert page.locator("#identify-progress").evaluate("p => p.value") == 1

    bench = load_bench()  # the server's bench simulated the runs: the fit finds its own values
    estimates = _rows(page.get_by_role("table", name="Estimates"))
    assert set(estimates) == set(KEYS)
    for key, truth in zip(KEYS, (bench.valve.bandwidth_hz, bench.spring.stiffness_n_per_mm)):
        value, low, high, initial, start = map(float, estimates[key])
        assert low < value < high and value == pytest.approx(truth, rel=0.03) and initial == pytest.approx(truth, rel=1e-3)
        assert start == pytest.approx(truth, rel=0.05)  # the bench's value or the frequency-domain fit's
    assert "started from the" in page.locator("#identify-title").inner_text()
    assert "force_n" in _rows(page.get_by_role("table", name="Residual RMS per channel"))

    page.get_by_label("Validation runs (not fitted)").select_option([unused])
    with page.context.expect_page() as opened:
        page.get_by_role("button", name="Open validation report").click()
    report = opened.value
    report.wait_for_load_state()
    assert "Model validation" in report.title() and "PASS" in report.title()
    report.close()

    versions = len(admin.get("/bench/config/versions").json())
    page.get_by_label("Version comment").fill("fitted in the browser")
    page.get_by_role("button", name="Accept as bench version").click()
    accepted = page.get_by_role("table", name="Accepted version")
    accepted.locator("caption").filter(has_text=f"Bench version {versions + 1}, in force from the next start").wait_for()
    rows = _rows(accepted)
    assert float(rows["valve.bandwidth_hz"][1]) == pytest.approx(float(estimates["valve.bandwidth_hz"][0]), rel=1e-3)
    assert "extension closed-loop bandwidth (Hz)" in rows
    stored = admin.get("/bench/config/versions").json()[-1]
    assert stored["comment"] == "fitted in the browser" and set(stored["provenance"]["run_ids"]) == set(fitted)
    page.screenshot(path=str(screenshots / "identify.png"), full_page=True)


def test_the_identify_view_hides_acceptance_from_operators(new_page, make_user):
    username, password = make_user("operator")
    page = new_page()
    log_in(page, username, password)
    page.get_by_role("button", name="Identify", exact=True).click()
    page.get_by_role("button", name="Start fit").wait_for()
    assert page.get_by_role("button", name="Accept as bench version").is_hidden()
    page.get_by_role("button", name="Start fit").click()  # nothing picked: the server says what is missing
    page.locator("#message").filter(has_text="Start fit: failed (422)").wait_for()

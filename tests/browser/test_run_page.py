"""A run's page: history filters, stored data with full detail on zoom, events, the frequency
response of a chirp with the dual-ten band, downloads.

Drives Debian's chromium against a real ``loadsim serve``; saves docs/screenshots/run-detail.png.
"""

from __future__ import annotations

import csv

import h5py
import numpy as np
import scipy.io
from playwright.sync_api import expect

from tests.api.live import unique
from tests.browser.journey import log_in, settle_idle, start_run, wait_state

ROWS = "() => document.querySelectorAll('#runs-table tbody tr').length"
RUN_TITLE = "() => { const p = document.getElementById('plot-run'); return p.layout && p.layout.title ? p.layout.title.text : ''; }"
WHOLE_RUN = f"() => ({RUN_TITLE})().startsWith('Stored data (') && !({RUN_TITLE})().includes(' in ')"  # the whole run, not a zoomed range
RUN_POINTS = "([lo, hi]) => document.getElementById('plot-run').data[0].x.filter((t) => t >= lo && t <= hi).length"


def _chirp(name: str) -> dict:
    """A 4 s, 1 kN force chirp from 1 to 20 Hz: short, feasible, and enough for a frequency response."""
    return {
        "name": name,
        "fade_in_s": 0.2,
        "fade_out_s": 0.2,
        "reference": [{"type": "chirp", "duration_s": 4, "amplitude": 1000, "start_hz": 1, "end_hz": 20}],
    }


def test_run_page_filters_zoom_events_frequency_response_and_downloads(new_page, make_user, admin, screenshots, tmp_path):
    name = unique("run page chirp")
    created = admin.post("/profiles", json=_chirp(name))
    assert created.status_code == 201, created.text
    username, password = make_user("operator")
    page = new_page()
    log_in(page, username, password)
    settle_idle(page)  # a trip a starved host left behind is reset first
    page.get_by_role("button", name="Take control").click()
    page.locator("#hdr-lease").filter(has_text=username).wait_for()
    page.get_by_label("Profile", exact=True).select_option(label=name)
    start_run(page)
    wait_state(page, ("idle",), 60)
    page.get_by_role("button", name="Release control").click()

    # History filters: the profile name finds the run; a state it is not in hides it.
    page.get_by_role("button", name="Runs", exact=True).click()
    page.get_by_label("Profile name").fill(name)
    page.wait_for_function(
        f"() => ({ROWS})() >= 1 && [...document.querySelectorAll('#runs-table tbody tr')].every((r) => r.textContent.includes('{name}'))"
    )
    runs = admin.get("/runs", params={"profile_name": name}).json()
    run = next(r for r in runs if r["state"] == "done")
    page.get_by_label("State", exact=True).select_option("tripped")
    page.wait_for_function(f"() => !document.querySelector('#runs-table a[href=\"#/runs/{run['id']}\"]')")
    page.get_by_label("State", exact=True).select_option("done")
    link = page.locator(f"#runs-table a[href='#/runs/{run['id']}']")
    link.wait_for()

    # The run's page: stored data (decimated), metrics, timing, events.
    link.click()
    assert page.url.endswith(f"#/runs/{run['id']}")
    page.get_by_role("table", name="Run metrics").get_by_text("rms_error_n (N)", exact=True).wait_for()  # the unit from the metric registry
    page.wait_for_function(WHOLE_RUN)
    assert page.evaluate("document.getElementById('plot-run').data.length") == 7
    expect(page.get_by_role("table", name="Run timing").get_by_text("late ticks")).to_be_visible()
    events = admin.get(f"/runs/{run['id']}/events").json()
    assert events, "a finished run has events"
    event_rows = page.get_by_role("table", name="Run events").locator("tbody tr")
    assert event_rows.count() == len(events)
    assert event_rows.first.locator("td").nth(1).inner_text() == events[0]["kind"]

    # Zoom: the range comes back at full detail (every stored sample in it).
    overview = page.evaluate(RUN_POINTS, [1.0, 2.0])
    page.evaluate("Plotly.relayout('plot-run', {'xaxis.range[0]': 1.0, 'xaxis.range[1]': 2.0})")
    page.wait_for_function(f"() => ({RUN_TITLE})().includes(' in 1..2 s')")
    zoomed = page.evaluate(RUN_POINTS, [1.0, 2.0])
    full = admin.get(f"/runs/{run['id']}/data", params={"channels": "force_n", "start_s": 1, "end_s": 2, "max_points": 200_000}).json()
    assert zoomed == len(full["time_s"]) == full["samples"] > overview, (overview, zoomed, full["samples"])
    page.evaluate("Plotly.relayout('plot-run', {'xaxis.autorange': true})")
    page.wait_for_function(WHOLE_RUN)

    # Frequency response of the chirp, with the dual-ten band and frequencies marked.
    frf = admin.get(f"/runs/{run['id']}/frf").json()
    expect(page.get_by_role("region", name="Frequency response")).to_be_visible()
    page.wait_for_function("() => { const p = document.getElementById('plot-frf'); return p.data && p.data[0].x.length > 5; }")
    plot = page.evaluate(
        "(() => { const p = document.getElementById('plot-frf'); return {n: p.data[0].x.length, shapes: p.layout.shapes, type: p.layout.xaxis.type}; })()"
    )
    assert plot["n"] == len(frf["freq_hz"]) and plot["type"] == "log"
    bands = [(s["yref"], s["y0"], s["y1"]) for s in plot["shapes"] if s["type"] == "rect"]
    assert bands == [
        ("y", -frf["gain_tolerance_db"], frf["gain_tolerance_db"]),
        ("y2", -frf["phase_tolerance_deg"], frf["phase_tolerance_deg"]),
    ]
    marks = sorted(s["x0"] for s in plot["shapes"] if s["type"] == "line")
    assert marks == sorted([frf["dual_ten_magnitude_hz"], frf["dual_ten_phase_hz"]])
    page.evaluate("window.scrollTo(0, 0)")
    page.screenshot(path=str(screenshots / "run-detail.png"), full_page=True)

    # Downloads, as the operator clicks them: CSV, MAT and HDF5 hold the same samples; the report opens.
    files = {}
    for label, suffix, href in (
        ("Download CSV", "csv", f"/api/v1/runs/{run['id']}/data.csv"),
        ("Download MAT", "mat", f"/api/v1/runs/{run['id']}/export?format=mat"),
        ("Download HDF5", "h5", f"/api/v1/runs/{run['id']}/export?format=h5"),
        ("Download report", "html", f"/api/v1/runs/{run['id']}/report"),
    ):
        link = page.get_by_role("link", name=label)
        assert link.get_attribute("href") == href
        with page.expect_download() as download_info:
            link.click()
        files[suffix] = tmp_path / f"run.{suffix}"
        download_info.value.save_as(files[suffix])
    with files["csv"].open(newline="") as f:
        rows = list(csv.reader(f))
    header, table = rows[0], np.array(rows[1:], dtype=np.float64)
    assert len(table) == run["samples"]
    mat = scipy.io.loadmat(files["mat"], squeeze_me=True)
    with h5py.File(files["h5"], "r") as h5:
        for i, name in enumerate(header):
            np.testing.assert_allclose(mat[name], table[:, i], rtol=1e-6, atol=1e-6, err_msg=name)
            np.testing.assert_allclose(h5[name][:], table[:, i], rtol=1e-6, atol=1e-6, err_msg=name)
    assert "<html" in files["html"].read_text()[:200].lower()

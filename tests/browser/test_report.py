"""The HTML report of a finished run in headless chromium, offline: its plots show the stored data.

The report is saved to a file and opened from there with every other request blocked (and
recorded), so it proves that the page needs nothing but itself. Saves docs/screenshots/report.png.
"""

from __future__ import annotations

import numpy as np
import pytest

from loadsim.physics.bench import load_bench
from loadsim.reports.run import actuator_force_n
from tests.api.live import settle, wait_bench_state, wait_run_final

#: A 9 s force chirp: long enough for a frequency response (8 s at least).
SWEEP = {
    "name": "browser report chirp",
    "fade_in_s": 0.5,
    "fade_out_s": 0.5,
    "reference": [{"type": "chirp", "duration_s": 9, "amplitude": 1000, "start_hz": 0.5, "end_hz": 10}],
}
MAX_POINTS = 600
FIGURES = ("force", "error", "valve", "motion", "pressures", "frf", "locus")


@pytest.fixture(scope="module")
def finished_run(admin) -> dict:
    settle(admin)
    assert admin.post("/bench/lease").status_code == 200
    try:
        started = admin.post("/runs", json={"profile": SWEEP})
        assert started.status_code == 201, started.text
        run = wait_run_final(admin, started.json()["id"], timeout_s=90)
        wait_bench_state(admin, "idle", 30)
    finally:
        admin.delete("/bench/lease")
    assert run["state"] == "done", run
    return run


def _figures(page) -> dict[str, list[dict]]:
    """Each drawn figure's traces as plotly holds them: meta (the channel), x and y."""
    return page.evaluate(
        """() => Object.fromEntries([...document.querySelectorAll('.js-plotly-plot')].map(gd => [gd.id,
            gd.data.map(t => ({meta: t.meta, x: Array.from(t.x), y: Array.from(t.y)}))]))"""
    )


def test_the_report_opens_offline_and_plots_the_stored_data(browser, admin, finished_run, screenshots, tmp_path):
    run_id = finished_run["id"]
    response = admin.get(f"/runs/{run_id}/report", params={"max_points": MAX_POINTS})
    assert response.status_code == 200
    report = tmp_path / "report.html"
    report.write_bytes(response.content)

    context = browser.new_context(viewport={"width": 1280, "height": 900})
    blocked, errors = [], []
    context.route(
        "**/*",
        lambda route: route.continue_() if route.request.url == report.as_uri() else (blocked.append(route.request.url), route.abort()),
    )
    page = context.new_page()
    page.on("pageerror", lambda error: errors.append(str(error)))
    try:
        page.goto(report.as_uri())
        page.wait_for_function(f"document.querySelectorAll('.js-plotly-plot').length === {len(FIGURES)}", timeout=30_000)
        figures = _figures(page)
        drawn = page.evaluate(
            "() => [...document.querySelectorAll('.js-plotly-plot')].map(gd => gd.querySelectorAll('.scatterlayer .trace path, .scatterlayer .trace .point').length)"
        )
        page.screenshot(path=str(screenshots / "report.png"), full_page=True)
    finally:
        context.close()
    assert blocked == [] and errors == []
    assert sorted(figures) == sorted(f"{run_id}-{name}" for name in FIGURES)
    assert all(count > 0 for count in drawn), drawn

    data = admin.get(f"/runs/{run_id}/data", params={"max_points": MAX_POINTS}).json()
    assert data["decimated"] and len(data["time_s"]) <= MAX_POINTS
    expected = {
        "force": ["force_ref_n", "force_n"],
        "valve": ["command_v", "spool_v"],
        "motion": ["test_position_mm", "test_velocity_est_mm_s"],
        "pressures": ["pressure_a_mpa", "pressure_b_mpa"],
    }
    for name, channels in expected.items():
        traces = figures[f"{run_id}-{name}"]
        assert [t["meta"] for t in traces] == channels
        for trace in traces:
            assert trace["x"] == data["time_s"] and trace["y"] == data["channels"][trace["meta"]], (name, trace["meta"])
    (error,) = figures[f"{run_id}-error"]
    assert error["y"] == [r - f for r, f in zip(data["channels"]["force_ref_n"], data["channels"]["force_n"])]
    locus = {t["meta"]: t for t in figures[f"{run_id}-locus"]}
    pressures = {name: np.asarray(data["channels"][name]) for name in ("pressure_a_mpa", "pressure_b_mpa")}
    assert (
        locus["load_locus"]["x"] == actuator_force_n(load_bench(), pressures).tolist()
        and locus["load_locus"]["y"] == data["channels"]["load_velocity_mm_s"]
    )
    frf = {t["meta"]: t for t in figures[f"{run_id}-frf"]}
    stored = admin.get(f"/runs/{run_id}").json()["metrics"]
    assert len(frf["gain_db"]["x"]) > 5 and frf["gain_db"]["x"][0] >= 0.5 and frf["gain_db"]["x"][-1] <= 10
    assert stored["dual_ten_bandwidth_hz"] > 0

"""The design view: bench parameters, Bode plots, the figures of thesis table 4-2, loading limits.

Drives Debian's chromium against a real ``loadsim serve``; saves docs/screenshots/design.png.
"""

from __future__ import annotations

import pytest

from tests.browser.journey import log_in


def _cells(table) -> list[list[str]]:
    return [row.locator("td").all_inner_texts() for row in table.locator("tbody tr").all()]


def test_design_view_shows_the_current_benchs_figures(new_page, make_user, admin, screenshots):
    username, password = make_user("viewer")
    page = new_page()
    log_in(page, username, password)
    page.get_by_role("button", name="Design", exact=True).click()

    # Bode plots: open and closed loop, extension and retraction, gain and phase.
    page.wait_for_function("() => { const p = document.getElementById('plot-bode'); return p.data && p.data.length === 8; }")
    bode = admin.get("/analysis/bode").json()
    traces = page.evaluate(
        "document.getElementById('plot-bode').data.map((d) => ({name: d.name, n: d.x.length, y0: d.y[0], axis: d.yaxis || 'y'}))"
    )
    names = {f"{d}, {loop} loop" for d in ("extension", "retraction") for loop in ("open", "closed")}
    assert {t["name"] for t in traces if t["axis"] == "y"} == names
    assert {t["name"] for t in traces if t["axis"] == "y2"} == {f"{name} phase" for name in names}
    assert all(t["n"] == len(bode["freq_hz"]) for t in traces)
    closed_gain = next(t for t in traces if t["name"] == "extension, closed loop" and t["axis"] == "y")
    assert closed_gain["y0"] == pytest.approx(bode["extension_closed_loop"]["gain_db"][0])

    # Table 4-2 for the current bench, as GET /analysis/linear computes it.
    linear = admin.get("/analysis/linear").json()
    figures = page.get_by_role("table", name="Design figures (thesis table 4-2)")
    rows = {cells[0]: cells[1:] for cells in _cells(figures)}
    for label, key in (
        ("phase margin (deg)", "phase_margin_deg"),
        ("-3 dB bandwidth (Hz)", "bandwidth_hz"),
        ("velocity error constant Kv (1/s)", "velocity_error_constant_1_s"),
        ("gain crossover (Hz)", "gain_crossover_hz"),
    ):
        for shown, direction in zip(rows[label], ("extension", "retraction")):
            assert float(shown) == pytest.approx(linear[direction]["closed_loop"][key], rel=1e-3), (label, direction)
    assert (
        figures.locator("th").first.inner_text()
        == f"closed loop, Kp = {linear['kp_v_per_n']:g} V/N, I/O delay {linear['io_delay_s'] * 1e3:g} ms"
    )
    assert float(rows["dual-ten bandwidth, 1 dB (Hz)"][0]) == pytest.approx(
        linear["extension"]["closed_loop"]["dual_ten_magnitude_hz"], rel=1e-3
    )

    # The bench's parameters by section, units from the key names.
    cylinder = {cells[0]: cells[1:] for cells in _cells(page.get_by_role("table", name="Bench parameters: cylinder"))}
    configuration = admin.get("/bench").json()["configuration"]
    assert cylinder["piston diameter"] == [f"{configuration['cylinder']['piston_diameter_mm']:g}", "mm"]
    assert cylinder["viscous friction"][1] == "N·s/mm"
    valve = {cells[0]: cells[1:] for cells in _cells(page.get_by_role("table", name="Bench parameters: valve"))}
    assert valve["rated flow"][1] == "L/min"

    # Loading limits: the default amplitudes, then others at a test-article speed.
    limits = page.get_by_role("table", name="Loading limits")
    expected = admin.get("/analysis/limits").json()["limits"]
    assert [float(c[0]) for c in _cells(limits)] == [row["amplitude_n"] for row in expected]
    page.get_by_label("Force amplitudes (N)").fill("2000,4000")
    page.get_by_label("Test-article speed (mm/s)").fill("20")
    page.get_by_role("button", name="Compute limits").click()
    page.locator("#design-limits-note").filter(has_text="20 mm/s").wait_for()
    expected = admin.get("/analysis/limits", params={"amplitudes_n": "2000,4000", "test_speed_mm_s": 20}).json()["limits"]
    shown = _cells(limits)
    assert [float(c[0]) for c in shown] == [2000, 4000]
    assert [float(c[1]) for c in shown] == pytest.approx([row["max_frequency_hz"] for row in expected], rel=1e-3)
    page.screenshot(path=str(screenshots / "design.png"))
    page.get_by_label("Force amplitudes (N)").fill("-5")
    page.get_by_role("button", name="Compute limits").click()
    page.locator("#message").filter(has_text="positive amplitudes").wait_for()

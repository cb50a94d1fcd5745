"""The online compensators from the bench view against a real ``loadsim serve``: a bad limit's 422
beside its field, the two switches exclusive, and the workflow of issue 13: a 1.5 kN 10 Hz sine
run without a compensator, then with amplitude-phase control switched on in the console; the live
plot shows the drive moving away from the reference, and the run's report has the Compensator
section, whose last first-harmonic error is at most 1 % against the uncompensated run's (measured
here on the same noise-free channel) above 10 %.

Saves docs/screenshots/compensator-console.png.
"""

from __future__ import annotations

import json

import numpy as np

from loadsim.analysis.harmonics import harmonic_error_pct
from tests.api.live import unique, wait_run_final
from tests.browser.journey import log_in, settle_idle, start_run

FREQ_HZ = 10.0
AMPLITUDE_N = 1500.0
DURATION_S = 6.0  # long enough to look at the live view while the sine runs, on a loaded machine
LAST_CYCLES = slice(5900, 6200)  # the last 3 cycles of the sine (after the 0.2 s fade-in)
FORCE_TRACES = (
    "() => (document.getElementById('plot-force').data || []).map((t) => ({name: t.name, x: Array.from(t.x), y: Array.from(t.y)}))"
)


def _sine(name: str) -> dict:
    return {
        "name": name,
        "fade_in_s": 0.2,
        "reference": [{"type": "sine", "duration_s": DURATION_S, "amplitude": AMPLITUDE_N, "freq_hz": FREQ_HZ}],
    }


def _run_id(page) -> str:
    page.locator("#hdr-run a").wait_for()
    return page.locator("#hdr-run a").get_attribute("href").removeprefix("#/runs/")


def _noise_free_error_pct(admin, run_id: str) -> float:
    data = admin.get(f"/runs/{run_id}/data", params={"channels": "force_ref_n,force_true_n", "max_points": 200_000}).json()
    assert not data["decimated"]
    ref, force = (np.asarray(data["channels"][name], dtype=float)[LAST_CYCLES] for name in ("force_ref_n", "force_true_n"))
    return harmonic_error_pct(ref, force, 0.001, FREQ_HZ)


def _report(page, run_id: str, folder):
    """The run's report as the operator downloads it from the run page, opened in a new page."""
    page.evaluate(f"location.hash = '#/runs/{run_id}'")  # no reload: the page keeps the lease
    link = page.get_by_role("link", name="Download report")
    link.wait_for()
    with page.expect_download() as download:
        link.click()
    path = folder / f"{run_id}.html"
    download.value.save_as(path)
    report = page.context.new_page()
    report.goto(path.as_uri())
    return report


def _drive_apart_n(page) -> float:
    """The largest |drive - reference| at the times both live traces hold (their buckets' extremes)."""
    traces = {t["name"]: t for t in page.evaluate(FORCE_TRACES)}
    if "drive" not in traces:
        return 0.0
    reference = {}
    for x, y in zip(traces["force reference"]["x"], traces["force reference"]["y"], strict=True):
        reference.setdefault(x, []).append(y)
    apart = 0.0
    for x, y in zip(traces["drive"]["x"], traces["drive"]["y"], strict=True):
        for r in reference.get(x, []):
            apart = max(apart, abs(y - r))
    return apart


def test_a_bad_limit_is_shown_beside_its_field_and_the_switches_are_exclusive(new_page, make_user, admin):
    username, password = make_user("operator")
    page = new_page()
    log_in(page, username, password)
    settle_idle(page)
    page.get_by_role("button", name="Take control").click()
    page.locator("#hdr-lease").filter(has_text=username).wait_for()

    gain = page.get_by_label("max amplitude gain", exact=True)
    gain.fill("0.5")
    page.get_by_role("button", name="Apply limits").click()
    page.locator("#amplitude-phase-control-max-gain-error").filter(has_text="greater than 1").wait_for()
    assert gain.get_attribute("aria-invalid") == "true"
    assert admin.get("/bench").json()["controller"]["amplitude_phase_control"]["max_gain"] == 2.0  # nothing changed
    page.get_by_label("max phase shift (deg)").fill("")
    page.get_by_role("button", name="Apply limits").click()  # both problems, each beside its field
    page.locator("#amplitude-phase-control-max-phase-deg-error").filter(has_text="number").wait_for()
    page.locator("#amplitude-phase-control-max-gain-error").filter(has_text="greater than 1").wait_for()

    gain.fill("1.5")
    page.get_by_label("max phase shift (deg)").fill("30")
    page.get_by_role("button", name="Apply limits").click()
    page.locator("#message").filter(has_text="Compensator limits: done").wait_for()
    assert page.locator("#amplitude-phase-control-max-gain-error").inner_text() == "" and gain.get_attribute("aria-invalid") is None
    apc = admin.get("/bench").json()["controller"]["amplitude_phase_control"]
    assert (apc["enabled"], apc["max_gain"], apc["max_phase_deg"]) == (False, 1.5, 30.0)

    apc_switch = page.get_by_role("switch", name="Amplitude-phase control")
    pvc_switch = page.get_by_role("switch", name="Peak-valley control")
    apc_switch.check()
    page.locator("#compensator-state").filter(has_text="Amplitude-phase control on").wait_for()
    pvc_switch.check()  # the other goes off in the same request, and the message says why
    page.locator("#message").filter(
        has_text="Peak-valley control on (Amplitude-phase control switched off: they are exclusive): done"
    ).wait_for()
    page.locator("#compensator-state").filter(has_text="Peak-valley control on").wait_for()
    assert not apc_switch.is_checked()
    controller = admin.get("/bench").json()["controller"]
    assert (controller["amplitude_phase_control"]["enabled"], controller["peak_valley_control"]["enabled"]) == (False, True)
    pvc_switch.uncheck()
    page.locator("#compensator-state").filter(has_text="off").wait_for()
    assert admin.get("/bench").json()["controller"]["peak_valley_control"]["enabled"] is False
    gain.fill("2")  # the bench's own limits again, for the tests after this one
    page.get_by_label("max phase shift (deg)").fill("45")
    page.get_by_role("button", name="Apply limits").click()
    page.locator("#message").filter(has_text="Compensator limits: done").wait_for()
    page.get_by_role("button", name="Release control").click()


def test_apc_switched_on_in_the_console_brings_a_10_hz_sine_to_1_percent(new_page, make_user, admin, screenshots, tmp_path):
    name = unique("browser apc 1.5 kN 10 Hz")
    made = admin.post("/profiles", json=_sine(name))
    assert made.status_code == 201, made.text
    username, password = make_user("operator")
    page = new_page()
    log_in(page, username, password)
    settle_idle(page)
    page.get_by_role("button", name="Take control").click()
    page.locator("#hdr-lease").filter(has_text=username).wait_for()
    page.get_by_label("Profile", exact=True).select_option(label=name)

    # Without a compensator: the drive is not drawn, and the sine's first harmonic is off by more than 10 %.
    assert not page.get_by_role("switch", name="Amplitude-phase control").is_checked()
    start_run(page)
    plain_id = _run_id(page)
    assert "drive" not in {t["name"] for t in page.evaluate(FORCE_TRACES)}
    assert wait_run_final(admin, plain_id, 60)["state"] == "done"
    uncompensated_pct = _noise_free_error_pct(admin, plain_id)
    assert uncompensated_pct > 10.0, uncompensated_pct
    settle_idle(page)

    # Amplitude-phase control switched on in the console before the run, with its gain bounded.
    page.get_by_label("max amplitude gain", exact=True).fill("1.5")
    page.get_by_role("button", name="Apply limits").click()
    page.locator("#message").filter(has_text="Compensator limits: done").wait_for()
    page.get_by_role("switch", name="Amplitude-phase control").check()
    page.locator("#compensator-state").filter(has_text="Amplitude-phase control on").wait_for()
    start_run(page)
    run_id = _run_id(page)
    assert run_id != plain_id
    page.wait_for_function(f"() => ({FORCE_TRACES})().some((t) => t.name === 'drive')")
    deadline_ms = 8000
    while _drive_apart_n(page) <= 150.0 and deadline_ms > 0:  # the drive moves away from the reference
        page.wait_for_timeout(250)
        deadline_ms -= 250
    assert _drive_apart_n(page) > 150.0
    page.locator("#compensator-state").filter(has_text="drive/target amplitude").wait_for()  # read while the sine runs
    page.screenshot(path=str(screenshots / "compensator-console.png"), full_page=True)
    run = wait_run_final(admin, run_id, 60)
    assert run["state"] == "done" and run["controller"]["amplitude_phase_control"]["enabled"] is True
    assert run["controller"]["amplitude_phase_control"]["max_gain"] == 1.5
    compensated_pct = _noise_free_error_pct(admin, run_id)

    report = _report(page, run_id, tmp_path)
    section = report.locator("section").filter(has=report.locator("h2", has_text="Compensator"))
    assert "amplitude-phase control" in section.inner_text()
    (last,) = [row.split("\t") for row in section.locator("tr").all_inner_texts() if row.startswith("last\t")]
    reported_pct = float(last[1])
    assert reported_pct <= 1.0 and reported_pct < uncompensated_pct / 10, (reported_pct, uncompensated_pct)
    assert compensated_pct <= 1.0, compensated_pct  # the same, over the last 3 cycles from the run's data
    report.close()
    plain_report = _report(page, plain_id, tmp_path)
    assert plain_report.locator("h2", has_text="Compensator").count() == 0
    plain_report.close()

    page.get_by_role("button", name="Bench", exact=True).click()
    page.get_by_role("switch", name="Amplitude-phase control").uncheck()
    page.locator("#compensator-state").filter(has_text="off").wait_for()
    page.get_by_label("max amplitude gain", exact=True).fill("2")  # the bench's own limit again
    page.get_by_role("button", name="Apply limits").click()
    page.locator("#message").filter(has_text="Compensator limits: done").wait_for()
    page.get_by_role("button", name="Release control").click()


def test_pvc_switched_on_mid_run_brings_the_shipped_cyclic_profile_to_its_peaks_and_valleys(new_page, make_user, admin, tmp_path):
    """The shipped cyclic profile (5 kN at 1 Hz about 2 kN, 20 cycles) started without a
    compensator; peak-valley control switched on in the console after three cycles. The report's
    cycles before the switch miss a peak or a valley by more than 1 % of the amplitude; the last
    cycle is within 1 % and well below the error before the switch."""
    (shipped,) = [p for p in admin.get("/profiles").json() if p["name"] == "Cyclic 5 kN at 1 Hz about a 2 kN preload"]
    username, password = make_user("operator")
    page = new_page()
    log_in(page, username, password)
    settle_idle(page)
    page.get_by_role("button", name="Take control").click()
    page.locator("#hdr-lease").filter(has_text=username).wait_for()
    page.get_by_label("Profile", exact=True).select_option(str(shipped["id"]))
    assert not page.get_by_role("switch", name="Peak-valley control").is_checked()
    start_run(page)
    run_id = _run_id(page)
    page.wait_for_function("() => Number(document.getElementById('live-time').textContent) >= 4.6", timeout=30_000)  # 3 cycles
    page.get_by_role("switch", name="Peak-valley control").check()
    page.locator("#compensator-state").filter(has_text="Peak-valley control on").wait_for()
    page.wait_for_function(f"() => ({FORCE_TRACES})().some((t) => t.name === 'drive')")
    run = wait_run_final(admin, run_id, 90)
    assert run["state"] == "done"
    (switch,) = run["settings_history"]
    assert switch["change"]["peak_valley_control"]["enabled"] is True and switch["time_s"] >= 4.5
    assert switch["time_s"] <= 12.0, f"switched too late to converge (a stalled page?): {switch}"  # 9 cycles left

    report = _report(page, run_id, tmp_path)
    section = report.locator("section").filter(has=report.locator("h2", has_text="Compensator"))
    assert "peak-valley control" in section.inner_text() and f"on at {switch['time_s']:g} s" in section.inner_text()
    cycles = json.loads(section.locator("details", has_text="Every cycle").locator("pre").text_content())
    report.close()
    assert len(cycles) == 20

    def worst(cycle):
        return max(abs(cycle["peak error (%)"]), abs(cycle["valley error (%)"]))

    before = [worst(c) for c in cycles if c["start (s)"] + 1.0 <= switch["time_s"]]
    assert before and max(before) > 1.0, before
    # Within 1 %, and clearly below the error before (PVC stops correcting within its 0.5 % tolerance).
    assert worst(cycles[-1]) <= 1.0 and worst(cycles[-1]) <= 0.75 * max(before), (cycles[-3:], before)
    page.get_by_role("button", name="Bench", exact=True).click()
    page.get_by_role("switch", name="Peak-valley control").uncheck()
    page.locator("#compensator-state").filter(has_text="off").wait_for()
    page.get_by_role("button", name="Release control").click()

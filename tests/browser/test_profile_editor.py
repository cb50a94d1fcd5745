"""The profile editor: segments, the server-sampled live preview, CSV tables, field errors, versions.

Drives Debian's chromium against a real ``loadsim serve``; saves docs/screenshots/profile-editor.png.
"""

from __future__ import annotations

import numpy as np
from playwright.sync_api import expect

from loadsim.profiles import Profile, sample_profile
from loadsim.storage.traces import minmax_indices
from tests.api.live import unique
from tests.browser.journey import log_in

PREVIEW = "() => { const p = document.getElementById('plot-editor'); return {t: p.data[0].x, ref: p.data[0].y, pos: p.data[1].y}; }"


def _wait_preview(page, condition: str) -> dict:
    """Wait until the preview plot satisfies ``condition`` (JS over d = duration_s, t, ref, pos); its traces."""
    page.wait_for_function(
        "() => { const p = document.getElementById('plot-editor'); if (!p || !p.data) return false;"
        " const d = Number(p.layout.title.text.match(/^Preview: ([0-9.e+-]+) s/)[1]), t = p.data[0].x, ref = p.data[0].y, pos = p.data[1].y;"
        f" return {condition}; }}"
    )
    return page.evaluate(PREVIEW)


def test_sample_endpoint_is_the_server_sampling_and_names_bad_fields(admin):
    body = {
        "name": "sample endpoint",
        "reference": [{"type": "ramp", "duration_s": 1, "to": 2000}, {"type": "sine", "duration_s": 4, "amplitude": 500, "freq_hz": 3}],
        "test_article": [{"type": "sine", "duration_s": 5, "amplitude": 2, "freq_hz": 1}],
    }
    response = admin.post("/profiles/sample", json=body)
    assert response.status_code == 200, response.text
    sampled = response.json()
    expected = sample_profile(Profile.model_validate(body), admin.get("/bench").json()["configuration"]["controller"]["period_s"])
    assert sampled["samples"] == expected.time_s.size == 5001
    assert sampled["duration_s"] == 5 and sampled["reference_unit"] == "N"
    index = minmax_indices(np.column_stack([expected.reference, expected.test_position_mm]), 2000)
    assert len(sampled["time_s"]) == index.size < expected.time_s.size  # decimated, peaks of both kept
    np.testing.assert_allclose(sampled["reference"], expected.reference[index])
    np.testing.assert_allclose(sampled["test_position_mm"], expected.test_position_mm[index])
    assert max(sampled["reference"]) == np.max(expected.reference)

    body["reference"][1]["freq_hz"] = 300
    response = admin.post("/profiles/sample", json=body)
    assert response.status_code == 422
    [error] = response.json()["detail"]
    assert error["loc"] == ["body", "reference", 1, "freq_hz"] and "200" in error["msg"]


def test_operator_writes_a_profile_with_preview_csv_table_errors_and_versions(new_page, make_user, screenshots, tmp_path):
    username, password = make_user("operator")
    name = unique("editor journey")
    page = new_page()
    log_in(page, username, password)
    page.get_by_role("button", name="Profiles", exact=True).click()

    # A shipped profile is read-only: it can be copied, not edited.
    page.get_by_label("Profile library").select_option(label="Loading 3 kN at 5 Hz")
    expect(page.get_by_role("button", name="Copy to my profiles")).to_be_visible()
    expect(page.get_by_role("button", name="Edit profile")).to_be_hidden()
    # A profile meant for another bench says so.
    page.get_by_label("Profile library").select_option(label="Identification: open-loop valve chirp, free piston")
    expect(page.locator("#profile-detail")).to_contain_text(
        "Meant for the bench “METU load simulator (2014), free piston” — not this console's bench (METU electro-hydraulic load simulator (2014))"
    )

    page.get_by_role("button", name="New profile").click()
    editor = page.get_by_role("region", name="Profile editor")
    editor.get_by_label("Name", exact=True).fill(name)
    editor.get_by_label("Description", exact=True).fill("a ramp, a sine and a table")
    # Segment 1: a ramp to 2 kN in 1 s (the new profile's hold, turned into a ramp).
    editor.get_by_label("Reference segment 1 type", exact=True).select_option("ramp")
    editor.get_by_label("Reference segment 1 end level (N)", exact=True).fill("2000")
    first = _wait_preview(page, "d === 1 && Math.max(...ref) === 2000")
    assert first["ref"][0] == 0 and first["t"][-1] == 1

    # Segment 2: a sine on the ramp's end level; the preview follows the edit.
    editor.get_by_label("New reference segment type", exact=True).select_option("sine")
    editor.get_by_role("button", name="Add reference segment").click()
    _wait_preview(page, "d === 3")
    editor.get_by_label("Reference segment 2 duration (s)", exact=True).fill("4")
    editor.get_by_label("Reference segment 2 frequency (Hz)", exact=True).fill("2")
    _wait_preview(page, "d === 5 && Math.abs(Math.max(...ref) - 3000) < 1")  # offset: the ramp's 2000 N

    # A bad value: the server's error shows next to the field, and the form says so.
    frequency = editor.get_by_label("Reference segment 2 frequency (Hz)", exact=True)
    frequency.fill("300")
    error = page.locator("#editor-reference-1-freq_hz-error")
    error.filter(has_text="200").wait_for()
    assert frequency.get_attribute("aria-invalid") == "true"
    assert "reference #2 freq_hz" in page.locator("#editor-errors").inner_text()
    frequency.fill("2")
    page.wait_for_function("() => document.getElementById('editor-reference-1-freq_hz-error').textContent === ''")

    # Segment 3: a table from a CSV file; a bad file is refused with its line number.
    editor.get_by_label("New reference segment type", exact=True).select_option("table")
    editor.get_by_role("button", name="Add reference segment").click()
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,force_n\n0,2000\n0.5,abc\n")
    csv_input = editor.get_by_label("Reference segment 3 CSV table (time_s, value)", exact=True)
    csv_input.set_input_files(str(bad))
    page.locator("#editor-reference-2-points-error").filter(has_text="line 3").wait_for()
    good = tmp_path / "table.csv"
    good.write_text("time_s,force_n\n0,2000\n0.5,2500\n1.0,1500\n1.5,1000\n2.0,0\n")
    csv_input.set_input_files(str(good))
    page.locator("#editor-reference-2-points-summary").filter(has_text="5 points from table.csv").wait_for()
    table = _wait_preview(page, "d === 7")
    assert abs(max(r for t, r in zip(table["t"], table["ref"]) if t > 5.2) - 2500) < 1
    assert abs(table["ref"][-1]) < 1e-6

    # Reorder: the table moves up, then back down (the preview's duration stays 7 s).
    editor.get_by_role("button", name="Move Reference segment 3 up").click()
    assert editor.locator("#editor-reference-1 legend").inner_text() == "2. table"
    editor.get_by_role("button", name="Move Reference segment 2 down").click()
    assert editor.locator("#editor-reference-2 legend").inner_text() == "3. table"

    # Test-article motion: a 7 s, 2 mm sine in the preview's second trace.
    editor.get_by_role("button", name="Add test-article segment").click()
    editor.get_by_label("Test-article segment 1 duration (s)", exact=True).fill("7")
    editor.get_by_label("Test-article segment 1 amplitude (mm)", exact=True).fill("2")
    _wait_preview(page, "d === 7 && Math.max(...pos) > 1.99")
    page.evaluate("window.scrollTo(0, 0)")
    page.screenshot(path=str(screenshots / "profile-editor.png"), full_page=True)
    unlabelled = page.evaluate(
        "[...document.querySelectorAll('input, select, textarea')].filter((e) => !e.labels.length).map((e) => e.id || e.outerHTML)"
    )
    assert unlabelled == [], f"form fields without a label: {unlabelled}"

    # Save: version 1 in the library.
    editor.get_by_role("button", name="Save profile").click()
    page.locator("#message").filter(has_text=f"saved “{name}” version 1").wait_for()
    expect(editor).to_be_hidden()
    library = page.get_by_label("Profile library")
    assert library.input_value() and library.locator("option:checked").inner_text() == name
    assert page.get_by_label("Version", exact=True).input_value() == "1"
    assert page.url.endswith(f"#/profiles/{library.input_value()}")

    # Edit: a new version; the first stays readable.
    page.get_by_role("button", name="Edit profile").click()
    assert "saves version 2" in editor.get_by_role("heading").inner_text()
    assert editor.get_by_label("Reference segment 3 type", exact=True).input_value() == "table"
    editor.get_by_label("Reference segment 1 end level (N)", exact=True).fill("2500")
    editor.get_by_role("button", name="Save profile").click()
    page.locator("#message").filter(has_text=f"saved “{name}” version 2").wait_for()
    assert page.get_by_label("Version", exact=True).input_value() == "2"
    versions = page.get_by_label("Version", exact=True)
    assert versions.locator("option").all_inner_texts() == ["1", "2 (latest)"]
    versions.select_option("1")
    page.locator("#profile-detail").filter(has_text="version 1 of 2").wait_for()
    versions.select_option("2")
    page.locator("#profile-detail").filter(has_text="version 2 of 2").wait_for()

    # Check feasibility of the new version.
    page.get_by_role("button", name="Check feasibility").click()
    page.locator("#check-summary").filter(has_text="Feasible").wait_for()
    assert page.locator("#check-summary").get_attribute("data-feasible") == "true"


def test_a_hinge_table_load_is_copied_edited_and_saved_in_its_table(new_page, make_user, admin):
    """The editor shows a profile's hinge table in its fields and rows, names a bad row beside its
    field, and saves the edited table with the profile."""
    shipped_name = "Hinge-moment table under a manoeuvre"
    username, password = make_user("operator")
    page = new_page()
    log_in(page, username, password)
    page.get_by_role("button", name="Profiles", exact=True).click()
    page.get_by_label("Profile library").select_option(label=shipped_name)
    page.get_by_role("button", name="Copy to my profiles").click()
    editor = page.get_by_role("region", name="Profile editor")
    rows = editor.get_by_label("Virtual load force rows (N: one line per schedule time, one value per position)")
    assert editor.get_by_label("Virtual load model", exact=True).input_value() == "hinge_table"
    expect(editor.get_by_label("Virtual load positions (mm, comma-separated, increasing)")).to_have_value("-8, -5, -2, 0, 2, 5, 8")
    expect(editor.get_by_label("Virtual load schedule times (s, one per force row; empty for a single row)")).to_have_value("0, 6, 12")
    expect(rows).to_have_value("-210, -84, -120, 0, 120, 84, 210\n-700, -280, -400, 0, 400, 280, 700\n-420, -168, -240, 0, 240, 168, 420")
    assert editor.get_by_label("Virtual load rate term (N·s/mm)", exact=True).input_value() == "2"
    # A row one value short is named by the server beside the table; a word is named at once.
    rows.fill("-210, -84, -120, 0, 120, 84, 210\n-700, -280, -400, 0, 400, 280\n-420, -168, -240, 0, 240, 168, 420")
    page.locator("#editor-virtual_load-force_n-error").filter(has_text="row 1 has 6 values; position_mm has 7").wait_for()
    rows.fill("-210, -84, -120, 0, 120, 84, abc")
    page.locator("#editor-virtual_load-force_n-error").filter(has_text='line 1: "abc" is not a number').wait_for()
    rows.fill("-210, -84, -120, 0, 120, 84, 210\n-700, -280, -400, 0, 400, 280, 700\n-420, -168, -240, 0, 240, 168, 500")
    page.wait_for_function("() => document.getElementById('editor-virtual_load-force_n-error').textContent === ''")
    name = unique("hinge table copy")
    editor.get_by_label("Name", exact=True).fill(name)
    editor.get_by_role("button", name="Save profile").click()
    page.locator("#message").filter(has_text=f"saved “{name}” version 1").wait_for()
    (stored,) = [p for p in admin.get("/profiles").json() if p["name"] == name]
    shipped = Profile.model_validate(next(p for p in admin.get("/profiles").json() if p["name"] == shipped_name)["body"])
    saved = Profile.model_validate(stored["body"])
    edited = [*shipped.virtual_load.force_n[:2], [*shipped.virtual_load.force_n[2][:-1], 500]]
    assert saved.virtual_load == shipped.virtual_load.model_copy(update={"force_n": edited})

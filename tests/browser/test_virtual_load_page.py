"""A virtual-load test in the browser: set up a spring in the profile editor, check it (the verdict,
the rendered dual-ten band, the Bode plot of the rendered impedance beside the commanded one), see
a negative stiffness refused with its margin named, run the accepted one and review its run page
(force against the test article's position, the virtual-load metrics); the live view draws force
against position during the run, and only during a run with a load (the stream says whether it has one).

Drives Debian's chromium against a real ``loadsim serve``; saves docs/screenshots/virtual-load.png (the check) and
virtual-load-run.png (the run's force against position).
"""

from __future__ import annotations

from playwright.sync_api import expect

from tests.api.live import short_profile, unique, wait_run_final
from tests.browser.journey import log_in, settle_idle, start_run, wait_state

SPRING = "Virtual spring 300 N/mm, 5 mm at 2 Hz"
BODE = "() => { const p = document.getElementById('plot-impedance'); return p.data ? p.data.map((t) => [t.name, t.y.length]) : []; }"
LIVE_LOAD = (
    "() => { const p = document.getElementById('plot-live-load'); if (!p || !p.data) return [0, 0, 0];"
    " const x = Array.from(p.data[0].x), y = Array.from(p.data[0].y);"
    " return [x.length, Math.max(...x) - Math.min(...x), Math.max(...y) - Math.min(...y)]; }"
)
LOAD_PLOT = "() => { const p = document.getElementById('plot-load'); return p.data ? p.data.map((t) => [t.name, t.x.length]) : []; }"


def _check(page, accepted: bool) -> str:
    page.get_by_role("button", name="Check feasibility").click()
    verdict = page.get_by_label("Virtual load verdict")
    page.wait_for_function(f"() => document.getElementById('check-load').dataset.accepted === '{str(accepted).lower()}'")
    return verdict.inner_text()


def test_operator_sets_up_checks_runs_and_reviews_a_virtual_spring(new_page, make_user, admin, screenshots):
    username, password = make_user("operator")
    name = unique("virtual spring")
    page = new_page()
    log_in(page, username, password)
    page.get_by_role("button", name="Profiles", exact=True).click()

    # The shipped spring, copied: its load shows in the editor's fields; a bad value is named by the server.
    page.get_by_label("Profile library").select_option(label=SPRING)
    page.get_by_role("button", name="Copy to my profiles").click()
    editor = page.get_by_role("region", name="Profile editor")
    editor.get_by_label("Name", exact=True).fill(name)
    assert editor.get_by_label("Virtual load model", exact=True).input_value() == "spring_damper_mass"
    stiffness = editor.get_by_label("Virtual load stiffness k (N/mm)", exact=True)
    assert stiffness.input_value() == "300"
    mass = editor.get_by_label("Virtual load mass m (kg)", exact=True)
    mass.fill("-2")
    page.locator("#editor-virtual_load-mass_kg-error").filter(has_text="greater than or equal to 0").wait_for()
    assert mass.get_attribute("aria-invalid") == "true"
    mass.fill("")
    page.wait_for_function("() => document.getElementById('editor-virtual_load-mass_kg-error').textContent === ''")
    # A hinge table offers its table editor; back to the spring, as shipped.
    editor.get_by_label("Virtual load model", exact=True).select_option("hinge_table")
    expect(editor.get_by_label("Virtual load force rows (N: one line per schedule time, one value per position)")).to_have_value(
        "-1500, 0, 1500"
    )
    editor.get_by_label("Virtual load positions (mm, comma-separated, increasing)").fill("-5, 5, 0")
    page.locator("#editor-virtual_load-position_mm-error").filter(has_text="strictly increasing").wait_for()
    editor.get_by_label("Virtual load model", exact=True).select_option("spring_damper_mass")
    editor.get_by_label("Virtual load stiffness k (N/mm)", exact=True).fill("300")
    editor.get_by_label("Virtual load max force (N)", exact=True).fill("5000")
    editor.get_by_role("button", name="Save profile").click()
    page.locator("#message").filter(has_text=f"saved “{name}” version 1").wait_for()
    stored = next(p for p in admin.get("/profiles").json() if p["name"] == name)
    assert stored["body"]["virtual_load"] == {**stored["body"]["virtual_load"], "model": "spring_damper_mass", "stiffness_n_per_mm": 300}

    # The check: accepted, with the margins and the rendered band; the Bode plot, rendered beside commanded.
    verdict = _check(page, True)
    assert verdict.startswith("Virtual load accepted") and "gain margin" in verdict and "rendered dual-ten band: gain" in verdict
    page.wait_for_function(f"() => ({BODE})().length === 4")
    traces = dict(page.evaluate(BODE))
    assert set(traces) == {"rendered gain", "commanded gain", "rendered phase", "commanded phase"} and min(traces.values()) > 100
    page.evaluate("window.scrollTo(0, 0)")
    page.screenshot(path=str(screenshots / "virtual-load.png"), full_page=True)

    # A negative stiffness beyond the article's own: refused, the margin named.
    page.get_by_role("button", name="Edit profile").click()
    editor.get_by_label("Virtual load stiffness k (N/mm)", exact=True).fill("-400")
    editor.get_by_role("button", name="Save profile").click()
    page.locator("#message").filter(has_text=f"saved “{name}” version 2").wait_for()
    refused = _check(page, False)
    assert refused.startswith("Virtual load REFUSED") and "gain_margin_db" in refused, refused

    # Back to 300 N/mm (version 3), run it, and review the run.
    page.get_by_role("button", name="Edit profile").click()
    editor.get_by_label("Virtual load stiffness k (N/mm)", exact=True).fill("300")
    editor.get_by_role("button", name="Save profile").click()
    page.locator("#message").filter(has_text=f"saved “{name}” version 3").wait_for()
    assert _check(page, True).startswith("Virtual load accepted")
    settle_idle(page)
    page.get_by_role("button", name="Bench", exact=True).click()
    page.get_by_role("button", name="Take control").click()
    page.locator("#hdr-lease").filter(has_text=username).wait_for()
    page.get_by_label("Profile", exact=True).select_option(label=name)
    start_run(page)
    # The live view draws force against position as the run goes (a run with a load: the stream says so):
    # the spring's line, some mm and kN long.
    expect(page.get_by_role("img", name="Live force against the test article's position")).to_be_visible()
    page.wait_for_function(f"() => {{ const [n, dx, dy] = ({LIVE_LOAD})(); return n > 50 && dx > 3 && dy > 1000; }}", timeout=20_000)
    wait_state(page, ("idle",), 60)
    page.get_by_role("button", name="Release control").click()

    (listed,) = admin.get("/runs", params={"profile_name": name}).json()
    run = wait_run_final(admin, listed["id"], 60)
    assert run["state"] == "done", run["state"]
    page.goto(f"/#/runs/{run['id']}")
    expect(page.get_by_role("region", name="Virtual load")).to_be_visible()
    page.wait_for_function(f"() => ({LOAD_PLOT})().length === 2")
    plotted = dict(page.evaluate(LOAD_PLOT))
    assert plotted.keys() == {"measured force (N)", "model's force virtual_load_n (N)"} and min(plotted.values()) > 500
    force_span = page.evaluate(
        "() => { const y = document.getElementById('plot-load').data[0].y; return Math.max(...y) - Math.min(...y); }"
    )
    assert force_span > 1500  # 300 N/mm over the article's motion of about +-3.5 mm (it yields under the load)
    metrics = page.get_by_role("table", name="Virtual-load metrics")
    metrics.get_by_text("rendered_stiffness_n_per_mm", exact=False).first.wait_for()
    row = metrics.locator("tr").filter(has_text="rendered_stiffness_n_per_mm")
    assert abs(float(row.locator("td").inner_text()) - run["metrics"]["rendered_stiffness_n_per_mm"]) < 1e-3 * abs(
        run["metrics"]["rendered_stiffness_n_per_mm"]
    )
    expect(metrics.locator("tr").filter(has_text="virtual_load_error_rms_n")).to_have_count(1)
    page.get_by_role("region", name="Virtual load").screenshot(path=str(screenshots / "virtual-load-run.png"))


def test_a_plain_run_does_not_show_the_live_force_against_position(new_page, make_user, admin):
    """The stream's ``bench.run.virtual_load`` is null for a run without a load: the live view keeps
    its time plots and leaves the force-against-position plot out."""
    username, password = make_user("operator")
    name = unique("plain sine")
    assert admin.post("/profiles", json=short_profile(8.0, name=name)).status_code == 201
    page = new_page()
    log_in(page, username, password)
    settle_idle(page)
    page.get_by_role("button", name="Bench", exact=True).click()
    page.get_by_role("button", name="Take control").click()
    page.locator("#hdr-lease").filter(has_text=username).wait_for()
    page.get_by_label("Profile", exact=True).select_option(label=name)
    start_run(page)
    page.wait_for_function("() => parseFloat(document.getElementById('live-time').textContent) > 1", timeout=15_000)
    assert page.get_by_role("img", name="Force reference and force", exact=True).is_visible()
    expect(page.get_by_role("img", name="Live force against the test article's position")).to_be_hidden()
    wait_state(page, ("idle",), 60)
    page.get_by_role("button", name="Release control").click()

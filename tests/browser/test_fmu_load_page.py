"""An FMU load in the browser: copy the shipped FMU spring, see its file, variable names and
parameters in the virtual-load editor, see a parameter typo caught in the editor and a variable
the FMU lacks refused by the check with the field named, check the fixed one (the FMU's name and
SHA-256 in the verdict), run it and review the run: its page and its report name the FMU and
its hash.

Drives Debian's chromium against a real ``loadsim serve``; the FMU is the library's
profiles/hil/spring-damper.fmu, which `make fmu` builds (built here as it does if absent).
"""

from __future__ import annotations

import hashlib
import subprocess
import sys

import pytest
from playwright.sync_api import expect

from tests.api.live import unique, wait_run_final
from tests.browser.journey import log_in, settle_idle, start_run, wait_state
from tests.conftest import REPO

FMU_SPRING = "FMU spring 300 N/mm, 5 mm at 2 Hz"
LIBRARY_FMU = REPO / "profiles" / "hil" / "spring-damper.fmu"


@pytest.fixture(scope="module")
def library_fmu_sha256() -> str:
    """The SHA-256 of the library's example FMU, built from its C source as `make fmu` does when absent."""
    if not LIBRARY_FMU.is_file():
        subprocess.run([sys.executable, str(REPO / "profiles" / "hil" / "fmu-src" / "build_fmu.py"), str(LIBRARY_FMU)], check=True)
    return hashlib.sha256(LIBRARY_FMU.read_bytes()).hexdigest()


def _check(page, accepted: bool) -> str:
    page.get_by_role("button", name="Check feasibility").click()
    page.wait_for_function(f"() => document.getElementById('check-load').dataset.accepted === '{str(accepted).lower()}'", timeout=60_000)
    return page.get_by_label("Virtual load verdict").inner_text()


def _save(page, editor, name: str, version: int) -> None:
    editor.get_by_role("button", name="Save profile").click()
    page.locator("#message").filter(has_text=f"saved “{name}” version {version}").wait_for()


def test_operator_sets_up_checks_runs_and_reviews_an_fmu_load(new_page, make_user, admin, library_fmu_sha256):
    username, password = make_user("operator")
    name = unique("fmu spring")
    page = new_page()
    log_in(page, username, password)
    page.get_by_role("button", name="Profiles", exact=True).click()

    # The shipped FMU spring, copied: the editor offers its file, variable names and parameters.
    page.get_by_label("Profile library").select_option(label=FMU_SPRING)
    page.get_by_role("button", name="Copy to my profiles").click()
    editor = page.get_by_role("region", name="Profile editor")
    editor.get_by_label("Name", exact=True).fill(name)
    assert editor.get_by_label("Virtual load model", exact=True).input_value() == "fmu"
    expect(editor.get_by_label("Virtual load FMU file (absolute, or in the profile library)")).to_have_value("hil/spring-damper.fmu")
    position = editor.get_by_label("Virtual load position input (mm)", exact=True)
    expect(position).to_have_value("x_mm")
    expect(editor.get_by_label("Virtual load force output (N)", exact=True)).to_have_value("F_n")
    expect(editor.get_by_label("Virtual load velocity input (mm/s)", exact=True)).to_have_value("v_mm_s")
    parameters = editor.get_by_label("Virtual load parameters (one “name = value” per line, set before the FMU initialises)")
    expect(parameters).to_have_value("k_n_per_mm = 300\nc_n_s_per_mm = 0")
    parameters.fill("k_n_per_mm = stiff")
    page.locator("#editor-virtual_load-parameters-error").filter(has_text='line 1: "stiff" is not a number').wait_for()
    parameters.fill("k_n_per_mm = 300")

    # A position input the FMU lacks: saved (the schema cannot know), refused by the check naming the field.
    position.fill("x_position")
    _save(page, editor, name, 1)
    refused = _check(page, False)
    assert refused.startswith("Virtual load REFUSED: profile → virtual_load → inputs → position_mm:"), refused
    assert "the FMU has no variable 'x_position'; its real input variables: x_mm, v_mm_s, a_mm_s2, t_s" in refused
    expect(page.locator("#message")).to_contain_text("Check feasibility: refused: profile → virtual_load → inputs → position_mm")

    # Fixed (version 2): accepted, the verdict naming the FMU, its file, its FMI version and its hash.
    page.get_by_role("button", name="Edit profile").click()
    editor.get_by_label("Virtual load position input (mm)", exact=True).fill("x_mm")
    _save(page, editor, name, 2)
    verdict = _check(page, True)
    assert verdict.startswith("Virtual load accepted: FMU spring_damper (spring-damper.fmu, FMI 2.0), SHA-256 " + library_fmu_sha256), (
        verdict
    )
    stored = next(p for p in admin.get("/profiles").json() if p["name"] == name)
    assert stored["version"] == 2 and stored["body"]["virtual_load"]["inputs"]["position_mm"] == "x_mm"
    assert stored["body"]["virtual_load"]["parameters"] == {"k_n_per_mm": 300}

    # Run it from the bench view.
    settle_idle(page)
    page.get_by_role("button", name="Bench", exact=True).click()
    page.get_by_role("button", name="Take control").click()
    page.locator("#hdr-lease").filter(has_text=username).wait_for()
    page.get_by_label("Profile", exact=True).select_option(label=name)
    start_run(page)
    wait_state(page, ("idle",), 90)
    page.get_by_role("button", name="Release control").click()
    (listed,) = admin.get("/runs", params={"profile_name": name}).json()
    run = wait_run_final(admin, listed["id"], 60)
    assert run["state"] == "done", run["trip_cause"]
    assert run["profile"]["virtual_load"]["sha256"] == library_fmu_sha256  # pinned at the start

    # Review: the run page names the FMU and its hash beside the force against position; so does the report.
    page.goto(f"/#/runs/{run['id']}")
    region = page.get_by_role("region", name="Virtual load")
    expect(region).to_be_visible()
    expect(page.get_by_label("Virtual load source")).to_have_text(
        f"Model: FMU spring_damper (spring-damper.fmu, FMI 2.0), SHA-256 {library_fmu_sha256}"
    )
    metrics = page.get_by_role("table", name="Virtual-load metrics")
    expect(metrics.locator("tr").filter(has_text="virtual_load_error_on_truth")).to_contain_text("true")
    stiffness = metrics.locator("tr").filter(has_text="rendered_stiffness_n_per_mm").locator("td")
    assert abs(float(stiffness.inner_text()) - 300) < 20
    report = admin.get(f"/runs/{run['id']}/report")
    assert report.status_code == 200 and library_fmu_sha256 in report.text and "spring-damper.fmu" in report.text

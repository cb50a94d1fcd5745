"""The bench view's drive choice against a real ``loadsim serve``: the done drives of the chosen
profile are offered, a run started from the page plays the one picked, and the run's view says so."""

from __future__ import annotations

from tests.api.live import settle, wait_run_final, wait_until
from tests.api.test_drives import chirp
from tests.browser.journey import log_in, start_run, wait_state


def test_a_run_started_from_the_page_plays_the_chosen_drive(new_page, make_user, admin):
    settle(admin)
    made = admin.post("/profiles", json=chirp("browser played chirp", duration_s=2.0))
    assert made.status_code == 201, made.text
    profile_id = made.json()["id"]
    started = admin.post("/drives", json={"profile_id": profile_id, "iterations": 2, "model_only": True})
    assert started.status_code == 202, started.text
    drive_id = started.json()["id"]
    wait_until(lambda: admin.get(f"/drives/{drive_id}").json()["state"] == "done", 120, interval_s=0.5, what="the drive")

    username, password = make_user("operator")
    page = new_page()
    log_in(page, username, password)
    page.get_by_role("button", name="Take control").click()
    page.locator("#hdr-lease").filter(has_text=username).wait_for()
    page.get_by_label("Profile", exact=True).select_option(str(profile_id))
    drive_choice = page.get_by_label("Drive", exact=True)
    drive_choice.locator(f"option[value='{drive_id}']").wait_for(state="attached")
    assert drive_choice.locator("option").count() == 2  # none, and the one drive of this profile
    drive_choice.select_option(str(drive_id))
    start_run(page)
    run_link = page.wait_for_function("() => { const a = document.querySelector('#hdr-run a'); return a && a.getAttribute('href'); }")
    run_id = run_link.json_value().removeprefix("#/runs/")
    wait_state(page, ("idle",), 60)
    run = wait_run_final(admin, run_id)
    assert run["state"] == "done" and run["compensator"]["method"] == "drive" and run["compensator"]["drive_id"] == drive_id

    page.goto(f"/#/runs/{run_id}")
    page.locator("#run-compensator").filter(has_text=f"Compensator: drive {drive_id}").wait_for()
    page.get_by_role("button", name="Bench", exact=True).click()
    page.get_by_role("button", name="Release control").click()
    page.locator("#hdr-lease").filter(has_text="free").wait_for()

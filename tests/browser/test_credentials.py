"""Passwords and users in the browser: the forced change after a reset, a change from the menu,
and an admin's users view (create, change a role, disable, reset)."""

from __future__ import annotations

import re

from playwright.sync_api import expect

from tests.api.live import login
from tests.browser.journey import log_in


def _submit_password(page, current: str, new: str, repeat: str | None = None) -> None:
    page.get_by_label("Current password").fill(current)
    page.get_by_label("New password", exact=True).fill(new)
    page.get_by_label("Repeat the new password").fill(new if repeat is None else repeat)
    page.get_by_role("button", name="Change password", exact=True).click()


def test_a_reset_password_is_replaced_before_the_console_opens(new_page, admin, make_user, live, screenshots):
    username, _ = make_user("operator")
    user_id = next(u["id"] for u in admin.get("/users").json() if u["username"] == username)
    generated = admin.post(f"/users/{user_id}/password-reset").json()["password"]
    page = new_page()
    page.goto("/")
    page.get_by_label("Username", exact=True).fill(username)
    page.get_by_label("Password", exact=True).fill(generated)
    page.get_by_role("button", name="Log in").click()
    page.locator("#password-why").filter(has_text="generated for you").wait_for()
    expect(page.locator("#console")).to_be_hidden()
    expect(page.locator("#password-cancel")).to_be_hidden()

    _submit_password(page, generated, "my new passphrase", "my new passphrase, mistyped")
    page.locator("#password-error").filter(has_text="the two new passwords differ").wait_for()
    _submit_password(page, generated, "password1234")
    page.locator("#password-error").filter(has_text="one of the most common passwords").wait_for()
    page.screenshot(path=str(screenshots / "change-password.png"))
    _submit_password(page, generated, "my new passphrase")
    page.locator("#hdr-user").filter(has_text=username).wait_for()
    expect(page.locator("#password-view")).to_be_hidden()
    expect(page.locator("#console")).to_be_visible()
    expect(page.locator("#nav-users")).to_be_hidden()  # an operator has no users view
    assert login(live.base_url, username, "my new passphrase")


def test_a_password_is_changed_from_the_menu(new_page, make_user, live):
    username, password = make_user("viewer")
    page = new_page()
    log_in(page, username, password)
    page.get_by_role("button", name="Change password").click()
    expect(page.locator("#console")).to_be_hidden()
    expect(page.locator("#password-cancel")).to_be_visible()
    page.get_by_role("button", name="Cancel").click()
    expect(page.locator("#console")).to_be_visible()
    page.get_by_role("button", name="Change password").click()
    _submit_password(page, "not my password", "a fresh good passphrase")
    page.locator("#password-error").filter(has_text="not your current password").wait_for()
    _submit_password(page, password, "a fresh good passphrase")
    page.locator("#message").filter(has_text="Password changed").wait_for()
    expect(page.locator("#console")).to_be_visible()
    assert login(live.base_url, username, "a fresh good passphrase")


def test_an_admin_manages_users_in_the_users_view(new_page, admin, live, screenshots):
    page = new_page()
    log_in(page, "admin", live.admin_password)
    page.get_by_role("button", name="Users", exact=True).click()
    page.get_by_label("New username").fill("Browser.Made")
    page.get_by_label("Initial password").fill("made in the browser")
    page.get_by_label("New user's role").select_option("operator")
    page.get_by_role("button", name="Create user").click()
    page.locator("#message").filter(has_text="Created operator browser.made").wait_for()
    row = page.get_by_role("row").filter(has_text="browser.made")
    row.get_by_label("Role of browser.made").select_option("viewer")
    page.locator("#message").filter(has_text="browser.made is now viewer").wait_for()
    row.get_by_role("button", name="Disable").click()
    page.locator("#message").filter(has_text="browser.made disabled").wait_for()
    row.get_by_role("button", name="Enable").wait_for()
    page.screenshot(path=str(screenshots / "users.png"), full_page=True)
    listed = next(u for u in admin.get("/users").json() if u["username"] == "browser.made")
    assert (listed["role"], listed["disabled"]) == ("viewer", True)
    row.get_by_role("button", name="Enable").click()
    page.locator("#message").filter(has_text="browser.made enabled").wait_for()
    row.get_by_role("button", name="Reset password").click()
    message = page.locator("#message").filter(has_text="New password of browser.made")
    message.wait_for()
    generated = message.inner_text().rsplit(": ", 1)[1]
    assert login(live.base_url, "browser.made", generated)
    # The admin's own row refuses what would lock them out, with the reason.
    own_row = page.locator("#users-table tbody tr").filter(has=page.locator("td:first-child", has_text=re.compile("^admin$")))
    own_row.get_by_role("button", name="Disable").click()
    page.locator("#message").filter(has_text="you cannot disable yourself").wait_for()

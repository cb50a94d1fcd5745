"""Fixtures of the browser suite: a real ``loadsim serve`` and Debian's chromium through Playwright.

The suite is skipped, with the reason, when ``/usr/bin/chromium`` or the ``playwright``
package is missing, except under CI (``$CI`` set), where that is a failure. Playwright's own
browser downloads are never used: chromium is launched from its Debian path.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.api.live import LiveServer, client, new_user
from tests.db import running_in_ci

CHROMIUM = Path(os.environ.get("LOADSIM_CHROMIUM", "/usr/bin/chromium"))  # Debian's chromium
REPO = Path(__file__).resolve().parents[2]
SCREENSHOTS = REPO / "docs" / "screenshots"
LAUNCH_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--no-first-run", "--use-gl=angle", "--use-angle=swiftshader",
]  # fmt: skip


def _missing() -> str | None:
    if importlib.util.find_spec("playwright") is None:
        return "the playwright package is not installed (`.venv/bin/pip install playwright`; no `playwright install` needed)"
    if not CHROMIUM.exists():
        return f"{CHROMIUM} is missing (`apt-get install -y chromium`)"
    return None


@pytest.fixture(scope="session", autouse=True)
def _browser_requirements() -> None:
    reason = _missing()
    if reason is not None:
        if running_in_ci():
            pytest.fail(f"CI must run the browser suite, but {reason}", pytrace=False)
        pytest.skip(f"browser suite: {reason}")


@pytest.fixture(scope="session")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    """``loadsim serve --no-realtime`` on a free loopback port over a fresh SQLite database."""
    folder = tmp_path_factory.mktemp("browser")
    server = LiveServer(folder / "data", f"sqlite:///{folder / 'loadsim.db'}")
    try:
        server.start()
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="session")
def admin(live: LiveServer) -> Iterator[httpx.Client]:
    with client(live.base_url, live.admin_token()) as http:
        yield http


@pytest.fixture(scope="session")
def make_user(live: LiveServer, admin: httpx.Client):
    """``make_user(role)`` -> (username, password) of a new user."""

    def make(role: str) -> tuple[str, str]:
        username, password, _token = new_user(live, admin, role, prefix=f"browser_{role}")
        return username, password

    return make


@pytest.fixture(scope="session")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=LAUNCH_ARGS)
        try:
            yield chromium
        finally:
            with contextlib.suppress(Exception):
                chromium.close()


@pytest.fixture
def new_page(browser, live: LiveServer):
    """``new_page()`` -> a page in a fresh browser context (its own cookies), closed afterwards.

    Uncaught script errors of any page fail the test.
    """
    contexts, errors = [], []

    def make():
        context = browser.new_context(base_url=live.base_url, viewport={"width": 1400, "height": 1000}, accept_downloads=True)
        context.set_default_timeout(20_000)
        contexts.append(context)
        page = context.new_page()
        page.on("pageerror", lambda error: errors.append(str(error)))
        return page

    yield make
    assert not errors, f"script errors in the console: {errors}"
    for context in contexts:
        with contextlib.suppress(Exception):
            context.close()


@pytest.fixture(scope="session")
def screenshots() -> Path:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    return SCREENSHOTS

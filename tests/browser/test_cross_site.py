"""Cross-site protection in a real browser: a page on another loopback port (same host, so
same-site: the browser sends the operator's SameSite=Strict cookie) posts plain HTML forms
to the console; they are refused with 403 and nothing happens. The console's own page,
under its Content-Security-Policy, logs in and acts without a single violation."""

from __future__ import annotations

import contextlib
import http.server
import threading

import pytest

from tests.api.live import API, settle, wait_bench_state
from tests.browser.journey import log_in

ATTACK = """<!doctype html><title>innocent</title>
<form id="lease" method="post" action="{console}{api}/bench/lease"></form>
<form id="arm" method="post" action="{console}{api}/bench/arm" target="arm-frame"></form>
<iframe name="arm-frame"></iframe>
<script>document.getElementById("arm").submit(); setTimeout(() => document.getElementById("lease").submit(), 500);</script>
"""


@pytest.fixture
def attacker(live):
    """A tiny http.server on another loopback port serving the attacking page."""
    page = ATTACK.format(console=live.base_url, api=API).encode()

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(page)))
            self.end_headers()
            self.wfile.write(page)

        def log_message(self, *_args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/"
    finally:
        server.shutdown()
        server.server_close()


def test_a_form_from_another_port_is_refused_and_the_console_itself_still_acts(new_page, make_user, admin, attacker, live):
    assert settle(admin)["state"] == "idle"  # a trip a starved host left behind is reset first
    username, password = make_user("operator")
    page = new_page()
    violations: list[str] = []
    page.on("console", lambda message: "Content Security Policy" in message.text and violations.append(message.text))
    log_in(page, username, password)
    cookie = next(c for c in page.context.cookies() if c["name"] == "loadsim_session")
    assert cookie["sameSite"] == "Strict" and cookie["httpOnly"]
    assert violations == []  # the console's page and its login, under its policy

    # The attack: the same browser, the operator's cookie, a form on another port.
    responses = []
    page.on("response", lambda response: responses.append(response) if response.request.method == "POST" else None)
    page.goto(attacker)
    page.wait_for_url(f"{live.base_url}{API}/bench/lease", timeout=10_000)
    refused = {r.url.removeprefix(f"{live.base_url}{API}"): (r.status, r.request.headers.get("origin")) for r in responses}
    assert refused == {"/bench/arm": (403, attacker.rstrip("/")), "/bench/lease": (403, attacker.rstrip("/"))}
    assert "cross-site request refused" in page.content()
    bench = admin.get("/bench").json()
    assert bench["state"] == "idle" and bench["lease"] is None  # neither the arm nor the lease happened
    assert [v for v in violations if "frame-ancestors 'none'" in v]  # nor may the attacker frame the answer
    violations.clear()

    # The console's own page, same cookie: it takes the lease and gives it back.
    page.goto("/")
    page.locator("#hdr-user").filter(has_text=username).wait_for()
    taken = page.evaluate(f"fetch('{API}/bench/lease', {{method: 'POST', credentials: 'same-origin'}}).then(r => r.status)")
    assert taken == 200 and admin.get("/bench").json()["lease"]["username"] == username
    released = page.evaluate(f"fetch('{API}/bench/lease', {{method: 'DELETE', credentials: 'same-origin'}}).then(r => r.status)")
    assert released == 204
    page.wait_for_function("() => document.querySelectorAll('.js-plotly-plot').length > 0", timeout=30_000)
    assert violations == []


def test_the_report_served_by_the_console_draws_under_its_own_policy(new_page, make_user, admin, live):
    """The self-contained report, opened from the server: inline plotly and scripts allowed by its CSP."""
    runs = admin.get("/runs", params={"limit": 1}).json()
    if not runs:
        settle(admin)
        assert admin.post("/bench/lease").status_code == 200
        try:
            started = admin.post("/runs", json={"profile": {"name": "csp report", "reference": [{"type": "hold", "duration_s": 1}]}})
            assert started.status_code == 201, started.text
        finally:
            with contextlib.suppress(Exception):
                wait_bench_state(admin, "idle", 60)
            admin.delete("/bench/lease")
        runs = admin.get("/runs", params={"limit": 1}).json()
    username, password = make_user("viewer")
    page = new_page()
    violations: list[str] = []
    page.on("console", lambda message: "Content Security Policy" in message.text and violations.append(message.text))
    log_in(page, username, password)
    response = page.goto(f"{API}/runs/{runs[0]['id']}/report")
    assert "script-src 'unsafe-inline'" in response.headers["content-security-policy"]
    assert response.headers["x-frame-options"] == "DENY"
    page.wait_for_function("() => document.querySelectorAll('.js-plotly-plot').length >= 3", timeout=30_000)
    assert violations == []

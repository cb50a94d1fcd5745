"""The web-security layer on a real server: settings from the environment (a Secure session
cookie), the security headers, the cross-site rule for cookie requests and the WebSocket,
and forwarded headers ignored unless a trusted proxy sends them."""

from __future__ import annotations

import json

import httpx
import pytest
from sqlalchemy import select
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from loadsim.storage.db import make_engine, session_factory
from loadsim.storage.models import AuditEntry
from tests.api.live import API, LiveServer, bearer, unique


def test_loadsim_secure_cookies_from_the_environment_marks_the_session_cookie_secure(tmp_path):
    live = LiveServer(tmp_path / "data", f"sqlite:///{tmp_path / 'loadsim.db'}", env={"LOADSIM_SECURE_COOKIES": "true"})
    try:
        live.start()
        with httpx.Client(base_url=f"{live.base_url}{API}", timeout=30) as http:
            response = http.post("/auth/token", data={"username": "admin", "password": live.admin_password})
        assert response.status_code == 200, response.text
        cookie = response.headers["set-cookie"]
        assert cookie.startswith("loadsim_session=") and "; Secure" in cookie and "HttpOnly" in cookie and "SameSite=strict" in cookie
        assert (tmp_path / "data" / "loadsim.log").read_text().count("Application startup complete") == 1  # the log file is written
    finally:
        live.stop()


def test_every_response_carries_the_security_headers_and_a_request_id(server):
    with httpx.Client(base_url=server.base_url, timeout=30) as http:
        responses = [http.get("/console/"), http.get(f"{API}/bench"), http.post(f"{API}/auth/token", data={})]
    assert [r.status_code for r in responses] == [200, 401, 422]
    ids = set()
    for response in responses:
        assert response.headers["x-frame-options"] == "DENY" and response.headers["x-content-type-options"] == "nosniff"
        policy = response.headers["content-security-policy"]
        assert (
            "frame-ancestors 'none'" in policy and "default-src 'self'" in policy and "'unsafe-inline'" not in policy.split("style-src")[0]
        )
        ids.add(response.headers["x-request-id"])
    assert len(ids) == 3
    log = (server.data_dir / "loadsim.log").read_text()
    request_id = responses[1].headers["x-request-id"]
    assert f"[{request_id}]: GET {API}/bench 401" in log  # the access line carries the request id


def test_a_state_changing_request_with_the_cookie_needs_the_console_s_origin(server):
    cookie = {"Cookie": f"loadsim_session={server.admin_token}"}
    own = server.base_url
    with httpx.Client(base_url=f"{server.base_url}{API}", timeout=30) as http:
        foreign = http.post("/bench/lease", headers={**cookie, "Origin": "http://127.0.0.1:1"})
        assert foreign.status_code == 403 and "cross-site request refused" in foreign.json()["detail"]
        assert http.post("/bench/lease", headers=cookie).status_code == 403  # neither Origin nor Referer
        assert http.post("/bench/lease", headers={**cookie, "Referer": "http://evil.example/page"}).status_code == 403
        assert http.get("/bench", headers=cookie).json()["lease"] is None
        assert http.post("/bench/lease", headers={**cookie, "Referer": f"{own}/console/"}).status_code == 200
        assert http.delete("/bench/lease", headers={**cookie, "Origin": own}).status_code == 204
        # A bearer token is not something a foreign page can make a browser send: no Origin needed.
        assert http.post("/bench/lease", headers={**bearer(server.admin_token), "Origin": "http://127.0.0.1:1"}).status_code == 200
        assert http.delete("/bench/lease", headers=bearer(server.admin_token)).status_code == 204


def test_the_stream_refuses_a_cookie_connection_from_a_foreign_origin(server):
    cookie = {"Cookie": f"loadsim_session={server.admin_token}"}
    for origin in ("http://127.0.0.1:1", None):
        with (
            pytest.raises(InvalidStatus) as refused,
            connect(server.server.ws_url, additional_headers=cookie, origin=origin, open_timeout=10),
        ):
            pass
        assert refused.value.response.status_code == 403
    with connect(server.server.ws_url, additional_headers=cookie, origin=server.base_url, open_timeout=10) as ws:
        assert json.loads(ws.recv(timeout=5))["type"] == "frame"
    with connect(server.server.ws_url, additional_headers=bearer(server.admin_token), origin="http://127.0.0.1:1", open_timeout=10) as ws:
        assert json.loads(ws.recv(timeout=5))["type"] == "frame"  # a script with a token


def test_x_forwarded_for_from_an_untrusted_peer_changes_neither_the_audit_nor_the_throttle(server):
    username = unique("forwarded")
    with httpx.Client(base_url=f"{server.base_url}{API}", timeout=30) as http:
        codes = [
            http.post(
                "/auth/token", data={"username": username, "password": "wrong-password"}, headers={"X-Forwarded-For": f"203.0.113.{n}"}
            ).status_code
            for n in range(1, 7)
        ]
    assert codes == [401] * 5 + [429]  # one address for all six: the TCP peer's, not the forwarded ones
    engine = make_engine(server.server.database_url)
    try:
        with session_factory(engine)() as session:
            addresses = session.scalars(select(AuditEntry.remote_addr).where(AuditEntry.target == username)).all()
    finally:
        engine.dispose()
    assert addresses == ["127.0.0.1"] * 5

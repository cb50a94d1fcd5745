"""The WebSocket stream: subscriptions, cookie authentication, and a client that misbehaves."""

from __future__ import annotations

import json
import time

import pytest
from websockets.sync.client import connect

from tests.api.live import bearer


def _frames(ws, count: int) -> list[dict]:
    return [json.loads(ws.recv(timeout=5)) for _ in range(count)]


def _settled(ws, want: set[str], timeout_s: float = 5.0) -> dict:
    """The first frame whose channels are ``want`` (a subscription takes effect at the next frame)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        frame = json.loads(ws.recv(timeout=5))
        if set(frame["channels"]) == want:
            return frame
    raise AssertionError(f"no frame with channels {sorted(want)} within {timeout_s:g} s")


def test_frames_arrive_at_the_display_rate_and_follow_a_subscription(server):
    with connect(server.server.ws_url, additional_headers=bearer(server.admin_token), open_timeout=10) as ws:
        started = time.monotonic()
        frames = _frames(ws, 25)
        elapsed = time.monotonic() - started
        assert 0.5 < elapsed < 3.0, f"25 frames in {elapsed:.2f} s (25 Hz expected)"
        assert all(f["type"] == "frame" and "bench" in f and "lost" in f for f in frames)
        assert [f["seq"] for f in frames] == sorted(f["seq"] for f in frames)

        ws.send(json.dumps({"channels": ["force_n", "spool_v", "no_such_channel"], "buckets": 5}))
        frame = _settled(ws, {"force_n", "spool_v"})  # unknown names are dropped
        assert frame["buckets"] <= 5
        ws.send(json.dumps({"channels": ["no_such_channel"]}))  # nothing known: the subscription stays
        assert set(_frames(ws, 3)[-1]["channels"]) == {"force_n", "spool_v"}


def test_the_session_cookie_authenticates_the_stream(server):
    cookie = {"Cookie": f"loadsim_session={server.admin_token}"}
    with connect(server.server.ws_url, additional_headers=cookie, open_timeout=10) as ws:
        assert json.loads(ws.recv(timeout=5))["type"] == "frame"


def test_a_malformed_message_does_not_end_subscriptions(server):
    """A malformed message is ignored (it used to end the receiver: later subscriptions were
    lost, and the server no longer answered a close)."""
    with connect(server.server.ws_url, additional_headers=bearer(server.admin_token), open_timeout=10, close_timeout=2) as ws:
        ws.send("this is not JSON")
        assert json.loads(ws.recv(timeout=5))["type"] == "frame"  # the stream goes on ...
        ws.send(json.dumps({"channels": ["command_v"]}))
        _settled(ws, {"command_v"})  # ... and so should subscriptions

"""The WebSocket stream: subscriptions, cookie authentication, and a client that misbehaves."""

from __future__ import annotations

import json
import time

from websockets.sync.client import connect

from tests.api.live import bearer, short_profile, wait_run_final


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
    with connect(server.server.ws_url, additional_headers=cookie, origin=server.base_url, open_timeout=10) as ws:  # the console's page
        assert json.loads(ws.recv(timeout=5))["type"] == "frame"


def test_a_malformed_message_does_not_end_subscriptions(server):
    """A malformed message is ignored (it used to end the receiver: later subscriptions were
    lost, and the server no longer answered a close)."""
    with connect(server.server.ws_url, additional_headers=bearer(server.admin_token), open_timeout=10, close_timeout=2) as ws:
        ws.send("this is not JSON")
        assert json.loads(ws.recv(timeout=5))["type"] == "frame"  # the stream goes on ...
        ws.send(json.dumps({"channels": ["command_v"]}))
        _settled(ws, {"command_v"})  # ... and so should subscriptions


def test_the_force_error_is_streamed_from_every_sample(server, admin, idle_bench):
    """force_error_n is reference - force at the full rate, bucketed like the signals: each
    bucket's error lies within the bounds the reference and force buckets allow."""
    wanted = {"force_ref_n", "force_n", "force_error_n"}
    with connect(server.server.ws_url, additional_headers=bearer(server.admin_token), open_timeout=10) as ws:
        ws.send(json.dumps({"channels": sorted(wanted), "buckets": 40}))
        _settled(ws, wanted)
        assert admin.post("/bench/lease").status_code == 200
        started = admin.post("/runs", json={"profile": short_profile(2.0, amplitude=2000.0)})
        assert started.status_code == 201, started.text
        buckets, largest_n = 0, 0.0
        for frame in _frames(ws, 60):
            run = frame["bench"]["run"]
            if not (run and run["run_id"] == started.json()["id"] and frame["buckets"]):
                continue
            ref, force, error = (frame["channels"][name] for name in ("force_ref_n", "force_n", "force_error_n"))
            for b in range(frame["buckets"]):
                assert (
                    ref["min"][b] - force["max"][b] - 1e-3 <= error["min"][b] <= error["max"][b] <= ref["max"][b] - force["min"][b] + 1e-3
                )
                largest_n = max(largest_n, abs(error["min"][b]), abs(error["max"][b]))
            buckets += frame["buckets"]
    wait_run_final(admin, started.json()["id"])
    assert admin.delete("/bench/lease").status_code == 204  # the next test's operator takes it
    assert buckets >= 200 and largest_n > 1.0, (buckets, largest_n)


VIEWERS = 200


async def _watch_with_a_crowd(url: str, headers: dict, seconds: float) -> tuple[list[float], int]:
    """Frame arrival times of one reader among VIEWERS idle viewers that also read their frames."""
    import asyncio

    from websockets.asyncio.client import connect as connect_async

    stop = asyncio.Event()

    async def drain(ws):
        while not stop.is_set():
            try:
                await asyncio.wait_for(ws.recv(), 1.0)
            except TimeoutError:
                continue

    # Each viewer reads from the moment it connects: frames left to pile up in 200 client buffers
    # while the rest connect would arrive as one burst the reader's own event loop must first get through.
    crowd, drainers = [], []
    for _ in range(VIEWERS):
        crowd.append(await connect_async(url, additional_headers=headers, open_timeout=30))
        drainers.append(asyncio.create_task(drain(crowd[-1])))
    arrivals = []
    try:
        async with connect_async(url, additional_headers=headers, open_timeout=30) as reader:
            deadline = time.monotonic() + seconds
            while time.monotonic() < deadline:
                await asyncio.wait_for(reader.recv(), 5.0)
                arrivals.append(time.monotonic())
    finally:
        stop.set()
        await asyncio.gather(*drainers, return_exceptions=True)
        await asyncio.gather(*(ws.close() for ws in crowd), return_exceptions=True)
    return arrivals, len(crowd)


def test_two_hundred_viewers_do_not_starve_the_stream(server):
    """Each frame is encoded once per subscription, not once per viewer: with 200 viewers a reader
    still gets frames at the display rate (a 3.9 s gap was seen when every viewer had its own)."""
    import asyncio

    arrivals, crowd = asyncio.run(_watch_with_a_crowd(server.server.ws_url, bearer(server.admin_token), 5.0))
    gaps = [b - a for a, b in zip(arrivals, arrivals[1:])]
    print(f"\n{crowd} viewers: {len(arrivals)} frames in 5 s, largest gap {max(gaps) * 1e3:.0f} ms")
    assert crowd == VIEWERS
    assert len(arrivals) >= 50, f"{len(arrivals)} frames in 5 s (25 Hz expected)"
    assert max(gaps) < 1.0, f"a {max(gaps):.2f} s gap between frames"

"""Floods of request bodies during a run are refused before they are read (413 or 401 within a
second) and the run goes on undisturbed to ``done``.

Each body is sent on a raw socket by a thread of its own while the test waits for the status
line, so the time measured is the server's answer, not the upload: a server that read the
50 MB before answering would take seconds (and parse them, starving the heartbeats).
"""

from __future__ import annotations

import socket
import threading
import time

from tests.api.live import API, short_profile, wait_run_final

FLOOD_BYTES = 50 * 1024 * 1024
ANSWER_WITHIN_S = 1.0
_CHUNK = b"[" * 65536


def flood(port: int, token: str | None, chunked: bool) -> tuple[int, float]:
    """POST 50 MB to /profiles/sample; (status, seconds from the headers to the status line)."""
    head = [f"POST {API}/profiles/sample HTTP/1.1", f"Host: 127.0.0.1:{port}", "Content-Type: application/json"]
    head.append("Transfer-Encoding: chunked" if chunked else f"Content-Length: {FLOOD_BYTES}")
    if token:
        head.append(f"Authorization: Bearer {token}")
    sock = socket.create_connection(("127.0.0.1", port), timeout=5)
    stop = threading.Event()

    def upload():
        sent = 0
        try:
            while sent < FLOOD_BYTES and not stop.is_set():
                sock.sendall(b"%x\r\n%s\r\n" % (len(_CHUNK), _CHUNK) if chunked else _CHUNK)
                sent += len(_CHUNK)
            if chunked:
                sock.sendall(b"0\r\n\r\n")
        except OSError:
            pass  # the server stopped reading or closed: expected once it has answered

    try:
        sock.sendall(("\r\n".join(head) + "\r\n\r\n").encode())
        started = time.monotonic()
        sender = threading.Thread(target=upload, daemon=True)
        sender.start()
        received = b""
        while b"\r\n" not in received:
            data = sock.recv(4096)
            if not data:
                break
            received += data
        elapsed_s = time.monotonic() - started
        return int(received.split(b" ", 2)[1]), elapsed_s
    finally:
        stop.set()
        sock.close()


def test_50_mb_bodies_during_a_60_s_run_are_refused_at_once_and_the_run_ends_done(server, idle_bench, make_user):
    _, _, viewer = make_user("viewer")
    viewer_token = viewer.headers["authorization"].removeprefix("Bearer ")
    _, _, operator = make_user("operator")
    assert operator.post("/bench/lease").status_code == 200
    started = operator.post("/runs", json={"profile": short_profile(60.0, name="flood 60 s")})
    assert started.status_code == 201, started.text
    run_id = started.json()["id"]
    try:
        time.sleep(2.0)  # the run is under way
        answers = {
            "unauthenticated, Content-Length": flood(server.server.port, None, chunked=False),
            "unauthenticated, chunked": flood(server.server.port, None, chunked=True),
            "viewer, Content-Length": flood(server.server.port, viewer_token, chunked=False),
            "viewer, chunked": flood(server.server.port, viewer_token, chunked=True),
        }
        print({case: f"{status} in {elapsed_s * 1e3:.0f} ms" for case, (status, elapsed_s) in answers.items()})
        assert {case: status for case, (status, _) in answers.items()} == {
            "unauthenticated, Content-Length": 413,  # too large: known from the header alone
            "unauthenticated, chunked": 401,  # no user: known before the first byte of the body
            "viewer, Content-Length": 413,
            "viewer, chunked": 413,  # counted as it streams and cut at the limit
        }
        assert all(elapsed_s < ANSWER_WITHIN_S for _, elapsed_s in answers.values()), answers
        assert operator.get(f"/runs/{run_id}").json()["state"] == "running"
    finally:
        run = wait_run_final(operator, run_id, 120)
        operator.delete("/bench/lease")
    assert run["state"] == "done", run.get("trip_cause")

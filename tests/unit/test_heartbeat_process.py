"""The heartbeat process: beats while the API writes to its pipe, stops when the API stalls
beyond its bound, exits when the pipe closes (the flood test in tests/api/test_heartbeat.py
shows a busy API cannot hold it back)."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from loadsim.runtime.channel import CommandServer


class _Worker:
    """A command server counting heartbeats, polled as the worker polls it between ticks."""

    def __init__(self, path):
        self.server = CommandServer(path)
        self.beats: list[float] = []
        self.hellos = 0

    def handle(self, _conn, command: str, args: dict) -> dict:
        if command == "hello":
            self.hellos += 1 if args.get("supervisor") else 0
        elif command == "heartbeat":
            self.beats.append(time.monotonic())
        return {}

    def serve(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.server.poll(self.handle, lambda _conn: None)
            time.sleep(0.001)


@pytest.fixture
def worker(tmp_path):
    w = _Worker(tmp_path / "worker.sock")
    yield w
    w.server.close()


def _start(worker: _Worker, stall_s: float) -> subprocess.Popen:
    args = ["--socket", str(worker.server.path), "--period-s", "0.05", "--stall-s", str(stall_s)]
    return subprocess.Popen([sys.executable, "-m", "loadsim.runtime.heartbeat", *args], stdin=subprocess.PIPE)


def test_it_beats_while_fed_stops_when_the_api_stalls_and_exits_with_the_pipe(worker):
    beats = _start(worker, stall_s=0.5)
    try:
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:  # fed every 0.1 s, as the API's thread does
            beats.stdin.write(b".")
            beats.stdin.flush()
            worker.serve(0.1)
        fed = list(worker.beats)
        assert worker.hellos == 1  # it introduced itself as a supervisor
        gaps = [b - a for a, b in zip(fed, fed[1:])]
        assert len(fed) >= 20 and max(gaps) < 0.5, (len(fed), max(gaps, default=None))

        worker.serve(2.0)  # the API falls silent: after its stall bound, no more beats
        assert worker.beats[-1] - fed[-1] < 0.5 + 0.2 and worker.beats[-1] < time.monotonic() - 1.0

        beats.stdin.close()  # the API has gone
        assert beats.wait(timeout=5) == 0
    finally:
        if beats.poll() is None:
            beats.kill()
            beats.wait()

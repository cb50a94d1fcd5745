"""Benchmark of the console under load: REST latency at 50 requests/s and 20 WebSocket
clients during a run, with the loop's jitter measured alongside and without that load.

Run from the repository root: ``.venv/bin/python tests/perf/bench_api.py [--duration-s 20] [--loaded-only]``.
Starts its own ``loadsim serve`` on a free loopback port with a fresh SQLite database.
Then ``/bench`` reads alone at 200 requests/s (four clients at 50/s). Goals (measured, not
asserted): REST p99 <= 50 ms, frame interval p99 <= 100 ms, loop jitter p99 <= 50 us and at most
0.01 % late ticks under load, 200 ``/bench`` reads/s sustained. ``--loaded-only`` runs the loaded
run alone (no quiet run, no ``/bench`` reads): the 10-minute late-tick figure in a third of the time.
"""

from __future__ import annotations

import argparse
import json
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
from websockets.sync.client import connect

ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _percentile(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(q / 100 * len(values)))] if values else float("nan")


class Server:
    def __init__(self, folder: Path):
        self.port = _free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        args = [sys.executable, "-m", "loadsim.cli.main", "serve", "--port", str(self.port), "--data-dir", str(folder)]
        # Output to a file, not a pipe: the server logs every request, and a pipe nobody reads fills and stalls it.
        log = folder / "server-output.log"
        with log.open("w") as output:
            self.process = subprocess.Popen(args, stdout=output, stderr=subprocess.STDOUT, text=True)
        self.password = None
        deadline = time.monotonic() + 180
        while self.password is None and time.monotonic() < deadline:
            found = re.search(r"password (\S+)", log.read_text())
            if found:
                self.password = found.group(1)
            else:
                time.sleep(0.2)
        while time.monotonic() < deadline:
            try:
                if httpx.get(self.base + "/docs", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.2)
        form = {"username": "admin", "password": self.password}
        self.token = httpx.post(self.base + "/api/v1/auth/token", data=form).json()["access_token"]
        self.headers = {"Authorization": f"Bearer {self.token}"}
        # The first admin's generated password must be changed before anything else.
        change = {"current_password": self.password, "new_password": f"bench-{self.token[-24:]}"}
        httpx.post(self.base + "/api/v1/auth/password", json=change, headers=self.headers).raise_for_status()

    def run(self, duration_s: float) -> str:
        profile = {
            "name": "api benchmark",
            "fade_in_s": 1,
            "fade_out_s": 1,
            "reference": [{"type": "chirp", "duration_s": duration_s, "amplitude": 1000, "start_hz": 0.1, "end_hz": 15}],
        }
        with httpx.Client(base_url=self.base, headers=self.headers, timeout=30) as client:
            client.post("/api/v1/bench/lease").raise_for_status()
            answer = client.post("/api/v1/runs", json={"profile": profile})
            answer.raise_for_status()
            return answer.json()["id"]

    def wait(self, run_id: str) -> dict:
        with httpx.Client(base_url=self.base, headers=self.headers, timeout=30) as client:
            for _ in range(3600):
                run = client.get(f"/api/v1/runs/{run_id}").json()
                if run["state"] not in ("pending", "running"):
                    return run
                client.post("/api/v1/bench/lease")
                time.sleep(0.5)
        raise SystemExit("the run did not end")

    def close(self) -> None:
        self.process.terminate()
        self.process.wait(timeout=60)


MIXED = ("/api/v1/bench", "/api/v1/runs?limit=10", "/api/v1/profiles", "/api/v1/auth/me")


def _rest_load(server: Server, stop: threading.Event, rate_hz: float, latencies: list[float], paths=MIXED) -> None:
    with httpx.Client(base_url=server.base, headers=server.headers, timeout=10) as client:
        next_at, i = time.monotonic(), 0
        while not stop.is_set():
            start = time.monotonic()
            client.get(paths[i % len(paths)])
            latencies.append(time.monotonic() - start)
            i += 1
            next_at += 1 / rate_hz
            time.sleep(max(0.0, next_at - time.monotonic()))


def _ws_client(server: Server, stop: threading.Event, gaps: list[float], frames: list[int]) -> None:
    url = server.base.replace("http", "ws") + "/api/v1/stream"
    with connect(url, additional_headers=server.headers, open_timeout=10) as ws:
        last = None
        count = 0
        while not stop.is_set():
            try:
                message = json.loads(ws.recv(timeout=2))
            except TimeoutError:
                continue
            now = time.monotonic()
            if last is not None and message.get("bench", {}).get("state") == "running":
                gaps.append(now - last)
            last = now
            count += 1
        frames.append(count)


def _jitter(run: dict) -> dict:
    timing = run["timing"] or {}
    late = timing.get("late_ticks")
    ticks = timing.get("ticks") or run.get("rows") or 0
    return {
        "p99_us": (timing.get("period_jitter_us") or {}).get("p99"),
        "late": late,
        "late_pct": 100 * late / ticks if ticks and late is not None else float("nan"),
    }


def _bench_reads(server: Server, duration_s: float) -> tuple[list[float], float]:
    """Latencies of ``/bench`` reads offered at 200/s by four clients, and the rate achieved."""
    stop = threading.Event()
    latencies: list[float] = []
    threads = [threading.Thread(target=_rest_load, args=(server, stop, 50.0, latencies, ("/api/v1/bench",))) for _ in range(4)]
    start = time.monotonic()
    for t in threads:
        t.start()
    time.sleep(duration_s)
    stop.set()
    for t in threads:
        t.join(timeout=10)
    return latencies, len(latencies) / (time.monotonic() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=20.0)
    parser.add_argument("--loaded-only", action="store_true", help="only the run under load: no quiet run, no /bench reads alone")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        server = Server(Path(tmp))
        try:
            quiet = None if args.loaded_only else server.wait(server.run(args.duration_s))
            stop = threading.Event()
            latencies: list[float] = []
            gaps: list[float] = []
            frames: list[int] = []
            threads = [threading.Thread(target=_rest_load, args=(server, stop, 50.0, latencies))]
            threads += [threading.Thread(target=_ws_client, args=(server, stop, gaps, frames)) for _ in range(20)]
            run_id = server.run(args.duration_s)
            for t in threads:
                t.start()
            loaded = server.wait(run_id)
            stop.set()
            for t in threads:
                t.join(timeout=10)
            reads, read_rate = ([], float("nan")) if args.loaded_only else _bench_reads(server, args.duration_s)
        finally:
            server.close()
    loaded_j = _jitter(loaded)
    quiet_j = _jitter(quiet) if quiet else None
    ratio = f"; ratio to quiet {loaded_j['p99_us'] / quiet_j['p99_us']:.2f}" if quiet_j and quiet_j["p99_us"] else ""
    print(f"bench_api: {args.duration_s:g} s chirp on the simulated bench, SQLite; 50 REST requests/s, 20 WebSocket clients")
    print(f"{'quantity':44} {'value':>10}  note")
    print("-" * 80)
    print(f"{'REST latency p50':44} {1000 * statistics.median(latencies):>8.1f}ms  {len(latencies)} requests")
    print(f"{'REST latency p99':44} {1000 * _percentile(latencies, 99):>8.1f}ms  goal <= 50 ms")
    print(f"{'frame interval p50 (25 Hz = 40 ms)':44} {1000 * statistics.median(gaps):>8.1f}ms  {sum(frames)} frames over 20 clients")
    print(f"{'frame interval p99':44} {1000 * _percentile(gaps, 99):>8.1f}ms  goal: frame latency <= 100 ms")
    if quiet_j:
        print(
            f"{'loop jitter p99 without load':44} {quiet_j['p99_us']:>8.1f}us  late ticks {quiet_j['late']} ({quiet_j['late_pct']:.3f} %)"
        )
    print(f"{'loop jitter p99 with load':44} {loaded_j['p99_us']:>8.1f}us  goal <= 50 us{ratio}")
    print(f"{'late ticks with load':44} {loaded_j['late_pct']:>9.3f}%  {loaded_j['late']} ticks; goal <= 0.01 %")
    if reads:
        print(
            f"{'/bench reads alone, offered 200/s':44} {read_rate:>8.1f}/s  p50 {1000 * statistics.median(reads):.1f} ms, p99 {1000 * _percentile(reads, 99):.1f} ms; goal 200/s"
        )


if __name__ == "__main__":
    main()

"""Benchmark of the browser console's live view over a long run: frame rate kept, frame
handling time in the page, and the JS heap after garbage collection (does it grow?).

Run from the repository root (the repository on the path, for ``tests.*``):
``PYTHONPATH=. .venv/bin/python tests/perf/bench_console.py [--duration-s 600]``.
Starts its own ``loadsim serve --no-realtime`` (tests/api/live.py) over a fresh SQLite
database, starts a user profile (a sine lasting the whole benchmark) over the API, and opens
the console's Bench view, all plots live, in headless Debian chromium (the browser suite's
launch arguments, SwiftShader for WebGL). If the run ends early (an unprivileged worker on a
loaded host trips on late ticks), the trip is reset and a new run started; the table counts
those restarts. The server's log is kept in $TMPDIR/bench-console-server.log.

Every minute it takes a heap snapshot over CDP (``HeapProfiler.takeHeapSnapshot``, which
collects garbage first) and sums what the page retains: the JS heap (every V8 object) and,
apart, the DOM and other embedder objects. Goal (measured, not asserted): JS heap at the end
<= 1.1 x at minute 1. It also prints V8's own used-heap figure (``Runtime.getHeapUsage``
after forced collections), which is not the retained set: it swung by 3.5 MiB between two
levels from one minute to the next while the snapshot's retained set stayed within 0.1 MiB.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from perfkit import print_table
from playwright.sync_api import sync_playwright

from tests.api.live import LiveServer, client, new_user, wait_bench_state
from tests.browser.conftest import CHROMIUM, LAUNCH_ARGS
from tests.browser.journey import log_in
from tests.browser.probe import PROBE

FRAME_HZ = 25.0  # the server's frame rate (settings.frame_hz)
WARMUP_S = 60.0  # the first heap reading (minute 1); timings are taken from here on
DRAIN_S = 20.0  # the probe's timings are handed over this often
STATE = "() => { const p = window.__probe; return { frames: p.frames, seq: p.seq, skipped: p.skipped, renders: p.renders }; }"
DRAIN = "() => window.__probe.drain()"


def percentile(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(q / 100 * len(values)))] if values else float("nan")


def heap_after_gc(cdp, readings: int = 5, gap_s: float = 0.3) -> float:
    """V8's used heap (MiB): the least over a few forced collections 0.3 s apart."""
    used = []
    for _ in range(readings):
        cdp.send("HeapProfiler.collectGarbage")
        cdp.send("HeapProfiler.collectGarbage")
        used.append(cdp.send("Runtime.getHeapUsage")["usedSize"] / 2**20)
        time.sleep(gap_s)
    return min(used)


def retained_mib(cdp) -> tuple[float, float]:
    """(JS heap, DOM and embedder) retained by the page, MiB, from one heap snapshot."""
    chunks: list[str] = []

    def collect(event: dict) -> None:
        chunks.append(event["chunk"])

    cdp.on("HeapProfiler.addHeapSnapshotChunk", collect)
    try:
        cdp.send("HeapProfiler.takeHeapSnapshot", {"reportProgress": False})
    finally:
        cdp.remove_listener("HeapProfiler.addHeapSnapshotChunk", collect)
    snapshot = json.loads("".join(chunks))
    meta = snapshot["snapshot"]["meta"]
    fields = meta["node_fields"]
    native = meta["node_types"][0].index("native")
    kind, size = fields.index("type"), fields.index("self_size")
    nodes = snapshot["nodes"]
    width = len(fields)
    sizes = [0, 0]
    for k in range(0, len(nodes), width):
        sizes[nodes[k + kind] == native] += nodes[k + size]
    return sizes[0] / 2**20, sizes[1] / 2**20


def run_live(http, run_id: str) -> bool:
    bench = http.get("/bench").json()
    return bench["state"] == "running" and (bench.get("run") or {}).get("run_id") == run_id


def ended(http, run_id: str) -> str:
    """How a run ended, from its stored state and the bench's trip."""
    bench = http.get("/bench").json()
    trip = bench.get("trip") or {}
    return f"{http.get(f'/runs/{run_id}').json()['state']} ({trip.get('cause', 'no trip')})"


def start_run(http, profile_id: int, attempts: int = 3) -> str:
    """POST /runs and wait until it runs; a host-starved trip (late ticks) is reset and retried."""
    for _ in range(attempts):
        run = http.post("/runs", json={"profile_id": profile_id})
        assert run.status_code in (200, 201, 202), run.text
        bench = wait_bench_state(http, ("running", "tripped"), 30)
        time.sleep(2)
        bench = http.get("/bench").json()
        if bench["state"] == "running":
            return run.json()["id"]
        print(f"the run did not keep running ({bench['state']}, {bench.get('trip')}); reset and retry", file=sys.stderr)
        wait_bench_state(http, ("tripped", "idle"), 60)
        http.post("/bench/reset")
        wait_bench_state(http, ("idle",), 30)
    raise SystemExit("the run would not start and keep running")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=600.0, help="how long the live view is watched (default 600)")
    parser.add_argument("--amplitude-n", type=float, default=3000.0)
    parser.add_argument("--freq-hz", type=float, default=1.0)
    args = parser.parse_args()
    if args.duration_s <= WARMUP_S:
        parser.error(f"--duration-s must be longer than the {WARMUP_S:g} s warm-up")

    with tempfile.TemporaryDirectory(prefix="bench-console-") as folder:
        log = Path(tempfile.gettempdir()) / "bench-console-server.log"
        log.unlink(missing_ok=True)
        server = LiveServer(Path(folder) / "data", f"sqlite:///{folder}/loadsim.db", log_path=log)
        server.start()
        try:
            return bench(server, args)
        finally:
            server.stop()


def bench(server: LiveServer, args) -> int:
    with client(server.base_url, server.admin_token()) as admin:
        username, password, token = new_user(server, admin, "operator", prefix="bench_console")
    with client(server.base_url, token) as http:
        run_s = args.duration_s + 180  # outlasts the page's start-up and the warm-up
        profile = {
            "name": f"bench console {args.amplitude_n:g} N {args.freq_hz:g} Hz",
            "fade_in_s": 1,
            "fade_out_s": 1,
            "reference": [{"type": "sine", "duration_s": run_s, "amplitude": args.amplitude_n, "freq_hz": args.freq_hz}],
        }
        created = http.post("/profiles", json=profile)
        assert created.status_code == 201, created.text
        assert http.post("/bench/lease").status_code in (200, 201)
        wait_bench_state(http, ("idle",), 60)
        profile_id = created.json()["id"]
        run_id = start_run(http, profile_id)
        restarts: list[str] = []

        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=LAUNCH_ARGS)
            context = browser.new_context(base_url=server.base_url, viewport={"width": 1400, "height": 1000})
            page = context.new_page()
            page.add_init_script(PROBE)  # frames, redraws and their timings, measured from outside the console
            errors: list[str] = []
            page.on("pageerror", lambda error: errors.append(str(error)))
            log_in(page, username, password)  # the same operator: the page renews the lease
            page.wait_for_function("() => window.__probe.renders > 10", timeout=60_000)
            cdp = context.new_cdp_session(page)
            opened = time.monotonic()

            heaps: list[tuple[float, float, float, float]] = []  # (s, JS heap, DOM, V8 used)
            ingest: list[float] = []
            render: list[float] = []
            start_state = None
            next_drain = next_heap = opened + WARMUP_S
            end = opened + args.duration_s
            while True:
                now = time.monotonic()
                if now >= next_drain or now >= end:
                    drained = page.evaluate(DRAIN)
                    if start_state is not None:  # samples before minute 1 are the warm-up
                        ingest += drained["ingest"]
                        render += drained["render"]
                    next_drain = now + DRAIN_S
                if now >= next_heap or now >= end:
                    heaps.append((now - opened, *retained_mib(cdp), heap_after_gc(cdp)))
                    print(
                        f"{now - opened:6.0f} s: JS heap {heaps[-1][1]:.2f} MiB, DOM {heaps[-1][2]:.2f} MiB, V8 used {heaps[-1][3]:.2f} MiB",
                        file=sys.stderr,
                        flush=True,
                    )
                    if start_state is None:
                        start_state = (time.monotonic(), page.evaluate(STATE))
                        page.evaluate(DRAIN)  # the GC pause is not frame handling
                    next_heap = now + 60
                if now >= end:
                    break
                http.post("/bench/lease")  # renewal, in case the page is too busy to
                if not run_live(http, run_id):
                    wait_bench_state(http, ("tripped", "idle"), 60)
                    restarts.append(f"{time.monotonic() - opened:.0f} s: {ended(http, run_id)}")
                    print(f"run ended early at {restarts[-1]}; a new one", file=sys.stderr, flush=True)
                    if http.get("/bench").json()["state"] == "tripped":
                        http.post("/bench/reset")
                        wait_bench_state(http, ("idle",), 30)
                    run_id = start_run(http, profile_id)
                page.wait_for_timeout(min(5000, max(100, 1000 * (min(next_drain, next_heap, end) - time.monotonic()))))

            end_at, end_state = time.monotonic(), page.evaluate(STATE)
            still_running = run_live(http, run_id)
            context.close()
            browser.close()
        http.post(f"/runs/{run_id}/abort")
        wait_bench_state(http, ("idle", "tripped"), 60)
        http.delete("/bench/lease")

    t0, s0 = start_state
    span_s = end_at - t0
    frames = end_state["frames"] - s0["frames"]
    expected = span_s * FRAME_HZ
    heap1, heap_end = heaps[0][1], heaps[-1][1]
    rows = [
        ("watched (from minute 1)", f"{span_s:.0f}", "s", f"run {'still running' if still_running else 'NOT running'} at the end"),
        ("runs ended early, restarted", f"{len(restarts)}", "runs", "; ".join(restarts) or "none"),
        ("frames received", f"{frames}", "frames", f"{frames / expected:.3f} of {expected:.0f} expected at {FRAME_HZ:g} Hz"),
        (
            "frames sent by the server",
            f"{end_state['seq'] - s0['seq']}",
            "frames",
            f"{(end_state['seq'] - s0['seq']) / span_s:.2f} per s (frame seq)",
        ),
        (
            "frames skipped (seq gaps)",
            f"{end_state['skipped'] - s0['skipped']}",
            "frames",
            "sent, but replaced by a newer one before the page took it",
        ),
        (
            "redraws",
            f"{end_state['renders'] - s0['renders']}",
            "redraws",
            f"{(end_state['renders'] - s0['renders']) / span_s:.1f} per s (at most 10)",
        ),
        ("ingest p50", f"{statistics.median(ingest):.3f}", "ms", f"{len(ingest)} frames"),
        ("ingest p99", f"{percentile(ingest, 99):.3f}", "ms", ""),
        ("render p50", f"{statistics.median(render):.2f}", "ms", f"{len(render)} redraws of the 5 plots"),
        ("render p99", f"{percentile(render, 99):.2f}", "ms", "the animation frames that redrew"),
        ("JS heap retained, minute 1", f"{heap1:.2f}", "MiB", "heap snapshot: every V8 object reachable"),
        (f"JS heap retained, at {heaps[-1][0]:.0f} s", f"{heap_end:.2f}", "MiB", ""),
        ("JS heap ratio end / minute 1", f"{heap_end / heap1:.3f}", "", "goal <= 1.1"),
        ("JS heap per minute", " ".join(f"{h[1]:.2f}" for h in heaps), "MiB", ""),
        (
            "DOM and embedder per minute",
            " ".join(f"{h[2]:.2f}" for h in heaps),
            "MiB",
            f"ratio end / minute 1 {heaps[-1][2] / heaps[0][2]:.3f}",
        ),
        (
            "V8 used heap per minute",
            " ".join(f"{h[3]:.2f}" for h in heaps),
            "MiB",
            "Runtime.getHeapUsage after GC, least of 5 (not the retained set)",
        ),
    ]
    print_table(f"console live view, {args.duration_s:g} s, {args.amplitude_n:g} N {args.freq_hz:g} Hz sine", rows)
    if errors:
        print(f"script errors in the page: {errors}", file=sys.stderr)
    return 0 if not errors else 1


if __name__ == "__main__":
    sys.exit(main())

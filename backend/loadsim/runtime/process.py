"""``loadsim worker``: the worker as a process of its own, commanded over a local socket."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

from loadsim.bench.base import BenchIO
from loadsim.channels import SIGNALS
from loadsim.physics.bench import BenchConfig
from loadsim.runtime.channel import CommandServer
from loadsim.runtime.loop import run_paced
from loadsim.runtime.ring import TraceRing
from loadsim.runtime.status import WorkerStatus
from loadsim.runtime.timing import request_realtime
from loadsim.runtime.worker import Worker

__all__ = ["serve_worker", "RING_SECONDS"]

#: The trace ring holds this much of the newest data.
RING_SECONDS = 30.0


def serve_worker(
    bench: BenchConfig,
    io: BenchIO,
    socket_path: Path,
    journal_dir: Path,
    ring_name: str | None = None,
    realtime: bool = True,
    exit_when_orphaned: bool = False,
    announce=print,
) -> WorkerStatus:
    """Own the bench until SIGTERM/SIGINT (a run in progress is aborted and unloaded first)
    or, with ``exit_when_orphaned``, until a lost supervisor's unload has finished."""
    ring = TraceRing.create(ring_name, round(RING_SECONDS / bench.controller.period_s), len(SIGNALS))
    worker = Worker(bench, io, journal_dir, ring=ring)
    if realtime:
        worker.realtime = request_realtime(cpu=(os.cpu_count() or 1) - 1)
    server = CommandServer(socket_path)
    stopping: list[int] = []
    supervisors: set = set()

    def on_signal(signum, _frame):
        stopping.append(signum)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)

    def handle(conn, command: str, args: dict) -> dict:
        if command == "hello" and args.get("supervisor"):
            supervisors.add(conn)
        result = worker.command(command, args)
        if conn in supervisors:
            # Any command the supervisor sends shows it alive: a slow one (a start under load)
            # holds its heartbeats back, and must not trip the run it started on its first tick.
            worker.heartbeat_ns = time.perf_counter_ns()
        return result

    def on_close(conn) -> None:
        supervisors.discard(conn)  # the heartbeat interlock notices the silence

    def between_ticks() -> None:
        server.poll(handle, on_close)
        if stopping and worker.state in ("running", "armed"):
            worker.command("abort")

    def should_stop() -> bool:
        if stopping:
            return worker.run is None and worker.state != "unloading"
        return exit_when_orphaned and worker.orphaned

    worker.connect()
    announce(f"worker ready: socket {socket_path}, ring {ring.name}, journals in {journal_dir}, realtime {worker.realtime}")
    try:
        run_paced(worker, should_stop, between_ticks)
    finally:
        io.close()
        server.close()
        ring.close()
        ring.unlink()
    announce(f"worker stopped in state {worker.state}")
    return worker.status()

"""One run in real time through the worker, without a server: ``loadsim run``."""

from __future__ import annotations

import os
import signal
from pathlib import Path

from loadsim.analysis.records import Record
from loadsim.bench.base import BenchIO
from loadsim.physics.bench import BenchConfig
from loadsim.profiles import Profile
from loadsim.runtime.journal import read_journal
from loadsim.runtime.loop import run_paced
from loadsim.runtime.timing import request_realtime
from loadsim.runtime.worker import Worker

__all__ = ["run_once"]


def run_once(
    bench: BenchConfig,
    profile: Profile,
    io: BenchIO,
    journal_dir: Path,
    realtime: bool = True,
    run_id: str | None = None,
) -> tuple[Record, dict]:
    """Arm, run the profile paced at the control period, unload; return the journaled record
    and the run's summary. SIGINT or SIGTERM aborts the run into a controlled unload."""
    worker = Worker(bench, io, journal_dir)
    if realtime:
        worker.realtime = request_realtime(cpu=(os.cpu_count() or 1) - 1)
    interrupted: list[int] = []

    def on_signal(signum, _frame):
        interrupted.append(signum)

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        worker.connect()
        run = {"profile": profile.model_dump(mode="json")}
        if run_id:
            run["run_id"] = run_id
        started = worker.command("start", {"run": run})

        def between_ticks():
            if interrupted and worker.state == "running":
                worker.command("abort")

        run_paced(worker, should_stop=lambda: worker.run is None, between_ticks=between_ticks)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        io.close()
    contents = read_journal(Path(journal_dir) / f"{started['run_id']}.journal")
    return contents.record(bench.controller.period_s), worker.last_run

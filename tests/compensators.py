"""Runs on a worker for the online compensators' tests."""

from loadsim.bench.simulated import SimulatedBench
from loadsim.physics.bench import load_bench
from loadsim.runtime.journal import read_journal
from loadsim.runtime.worker import Worker
from tests.conftest import BENCHES


def worker_run(tmp_path, profile, controller, at_tick=None, change=None, abort_at=None):
    """A run on a worker (simulated bench): its journal's record and the worker; ``change``
    (controller overrides) is sent at run tick ``at_tick``, an abort at ``abort_at``."""
    bench = load_bench(BENCHES / "metu-2014.yaml")
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    run_id = worker.command("start", {"run": {"profile": profile.model_dump(mode="json"), "controller": controller}})["run_id"]
    for _ in range(10**6):
        if worker.run is None:
            break
        if at_tick is not None and worker.run_rows == at_tick:
            worker.command("set_controller", {"controller": change})
        if abort_at is not None and worker.run_rows == abort_at:
            worker.command("abort")
            abort_at = None
        worker.tick()
    return read_journal(tmp_path / f"{run_id}.journal").record(bench.controller.period_s), worker

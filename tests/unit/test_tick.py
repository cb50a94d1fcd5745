"""The worker's compiled tick: one compiled call per period on the simulated bench gives the
very record, trips and events of the tick through the plain BenchIO interface, allocates
nothing, and reports its cost by part."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from loadsim.bench.base import BenchIO
from loadsim.bench.simulated import SimulatedBench
from loadsim.channels import SIGNALS
from loadsim.physics.bench import load_bench
from loadsim.profiles import Profile
from loadsim.runtime.journal import read_journal
from loadsim.runtime.loop import run_paced
from loadsim.runtime.ring import TraceRing
from loadsim.runtime.worker import Worker
from tests.conftest import BENCHES, REPO


class PlainBench(BenchIO):
    """The simulated bench seen only through BenchIO: the worker reads and writes it from Python."""

    def __init__(self, bench):
        self.sim = SimulatedBench(bench)

    def configure(self, force_n: float, test_position_mm: float) -> None:
        self.sim.configure(force_n, test_position_mm)

    def read(self) -> np.ndarray:
        return self.sim.read()

    def write(self, command_v: float, setpoint_mm: float, setpoint_speed_mm_s: float, valve_enabled: bool) -> None:
        self.sim.write(command_v, setpoint_mm, setpoint_speed_mm_s, valve_enabled)

    def safe(self) -> None:
        self.sim.safe()


def ramp(to_n: float = 6000.0, duration_s: float = 0.6) -> Profile:
    return Profile.model_validate(
        {
            "name": "ramp",
            "preload_n": 1000.0,
            "reference": [{"type": "ramp", "duration_s": duration_s, "to": to_n}, {"type": "hold", "duration_s": 0.2}],
            "test_article": [{"type": "sine", "duration_s": duration_s + 0.2, "amplitude": 1.0, "freq_hz": 2.0}],
        }
    )


def run_through(bench, io, folder, profile: Profile, limits: dict | None = None, ring_rows: int = 4096):
    """Tick a run to its end; (journal contents, ring rows, summary, events)."""
    ring = TraceRing.create(None, ring_rows, len(SIGNALS))
    try:
        worker = Worker(bench, io, folder, ring=ring)
        worker.connect()
        worker.command("start", {"run": {"profile": profile.model_dump(mode="json"), "limits": limits or {}, "run_id": "run"}})
        for _ in range(20_000):
            if worker.run is None:
                break
            worker.tick()
        _, rows, _, _ = ring.read_since(0)
        return read_journal(folder / "run.journal"), rows, worker.last_run, worker.events
    finally:
        ring.close()
        ring.unlink()


@pytest.mark.parametrize(
    ("action", "limits", "end"),
    [
        (None, {}, "done"),
        ("unload", {"force_limit_n": 4000.0}, "tripped"),
        ("valve_off", {"force_limit_n": 4000.0}, "tripped"),
    ],
)
def test_the_compiled_tick_equals_the_tick_through_python_io(tmp_path, action, limits, end):
    """On the simulated bench the whole tick is one compiled call, an interlock acted on
    between its check and its write; through BenchIO the worker reads and writes in Python.
    Both give the same journal, ring rows, end, trip and events, row for row."""
    bench = load_bench(BENCHES / "metu-2014.yaml", [f"interlocks.force_action={action}"] if action else [])
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    fused = run_through(bench, SimulatedBench(bench), tmp_path / "a", ramp(), limits)
    plain = run_through(bench, PlainBench(bench), tmp_path / "b", ramp(), limits)
    assert fused[2]["end_state"] == plain[2]["end_state"] == end
    np.testing.assert_array_equal(fused[0].rows, plain[0].rows)
    np.testing.assert_array_equal(fused[1], plain[1])
    assert fused[2]["cause"] == plain[2]["cause"] and fused[2]["rows"] == plain[2]["rows"]
    assert fused[3] == plain[3]
    if end == "tripped":
        trip = fused[2]["cause"]
        assert trip["cause"] == "force_limit" and trip["values"]["force_n"] > 4000.0
        force = fused[0].rows[:, SIGNALS.index("force_n")]
        first_over = int(np.argmax(np.abs(force) > 4000.0))
        command = fused[0].rows[first_over:, SIGNALS.index("command_v")]
        if action == "valve_off":
            assert np.all(command == 0.0)  # nulled in the very tick that tripped
        else:
            assert command[0] != 0.0 and np.any(command[1:] != 0.0)  # still under control: the unload ramp


def test_a_run_starts_without_compiling_the_tick_again(tmp_path):
    """The tick is compiled (or loaded) once, when the worker connects: a run's arrays have the types
    the idle tick's have, so a start command never compiles inside it (a cold compile outlasts the
    server's command timeout)."""
    from loadsim.runtime import tick as kernel

    bench = load_bench(BENCHES / "metu-2014.yaml")
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    compiled = len(kernel.simulated_tick.signatures)
    worker.command("start", {"run": {"profile": ramp().model_dump(mode="json"), "run_id": "run"}})
    for _ in range(10):
        worker.tick()
    worker.command("abort", {"run_id": "run"})
    assert len(kernel.simulated_tick.signatures) == compiled


def test_the_tick_allocates_nothing(tmp_path):
    """A thousand ticks of a run with a ring and a journal, flushes included, make no
    allocation of compiled memory (numba's runtime counts every one)."""
    script = textwrap.dedent(
        f"""
        import json
        from pathlib import Path
        from numba.core.runtime import rtsys
        from loadsim.bench.simulated import SimulatedBench
        from loadsim.channels import SIGNALS
        from loadsim.physics.bench import load_bench
        from loadsim.profiles import load_profile
        from loadsim.runtime.ring import TraceRing
        from loadsim.runtime.worker import Worker

        bench = load_bench(Path({str(BENCHES / "metu-2014.yaml")!r}))
        profile = load_profile(Path({str(REPO / "profiles" / "thesis" / "loading-3kn-5hz.yaml")!r}))
        ring = TraceRing.create(None, 3000, len(SIGNALS))
        worker = Worker(bench, SimulatedBench(bench), Path({str(tmp_path)!r}), ring=ring)
        worker.connect()
        worker.command("start", {{"run": {{"profile": profile.model_dump(mode="json")}}}})
        for _ in range(10):
            worker.tick()
        before = rtsys.get_allocation_stats()
        for _ in range(1000):
            worker.tick()
        after = rtsys.get_allocation_stats()
        print(json.dumps({{"alloc": after.alloc - before.alloc, "mi_alloc": after.mi_alloc - before.mi_alloc,
                          "rows": worker.run_rows, "state": worker.state}}))
        worker.fail("done")
        ring.close()
        ring.unlink()
        """
    )
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600, env=env)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result == {"alloc": 0, "mi_alloc": 0, "rows": 1010, "state": "running"}


def test_the_paced_loop_times_the_tick_by_part(rigid_bench, tmp_path):
    """A paced run's timing: tick cost, its compiled part within it, the Python between
    ticks and the journal flushes (every 50 ms) apart."""
    profile = Profile.model_validate({"name": "hold", "preload_n": 1000.0, "reference": [{"type": "hold", "duration_s": 0.3}]})
    worker = Worker(rigid_bench, SimulatedBench(rigid_bench), tmp_path)
    worker.connect()
    worker.command("start", {"run": {"profile": profile.model_dump(mode="json")}})
    run_paced(worker, should_stop=lambda: worker.run is None)
    timing = worker.last_run["timing"]
    parts = timing["breakdown_us"]
    assert timing["ticks"] >= 300
    assert 0 < parts["kernel"]["p50"] <= timing["tick_cost_us"]["p50"]
    assert parts["between"]["p50"] > 0
    assert parts["flush"] is not None and parts["flush"]["p50"] > 0

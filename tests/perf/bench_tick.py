"""Benchmark of the real-time tick's call from Python, and of a run's end between ticks.

Run from the repository root: ``PYTHONPATH=. .venv/bin/python tests/perf/bench_tick.py [--ticks 3000] [--runs 5]``.
A worker on the simulated bench (a trace ring attached, as ``loadsim worker`` has) runs the
60 s thesis chirp. Its tick's compiled entry is called from Python

- back to back (caches warm), beside an empty compiled function on the same bound argument
  (the call's own cost: converting the one :class:`~loadsim.runtime.tick.TickArgs`);
- once a period after a sleep, as the paced loop does: without a rehearsal, and with the
  worker's rehearsal (a dry run on copies, :meth:`~loadsim.runtime.worker.Worker.rehearse`)
  ``--lead-us`` before the deadline, as :class:`~loadsim.runtime.timing.Pacer` calls it.

p50 and p99 in us (wall clock), against the 20 us goal for the tick's p99. Then ``--runs``
short runs each end in a paced loop: the worker's ``after_tick`` of the tick that ends the run
(the unload completed: valve off, summary, journal closed) and of the tick after it, median
and max in ms; a tick late by more than 0.5 ms needs more than about 1.4 ms here. On a tree
without rehearsals the rehearsal row says so.
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from pathlib import Path

from loadsim.bench.simulated import SimulatedBench
from loadsim.channels import SIGNALS
from loadsim.compiled import entry, njit
from loadsim.physics.bench import load_bench
from loadsim.profiles import Profile, load_profile
from loadsim.runtime.ring import TraceRing
from loadsim.runtime.worker import Worker

ROOT = Path(__file__).resolve().parents[2]
GOAL_US = 20.0
_clock = time.perf_counter_ns


@njit(cache=True)
def _nothing(a, late, heartbeat_age_s):
    return 0


def _quantiles_us(values_ns: list[int]) -> tuple[float, float]:
    values = sorted(values_ns)
    return values[len(values) // 2] / 1e3, values[int(0.99 * (len(values) - 1))] / 1e3


def _paced(worker: Worker, ticks: int, period_ns: int, lead_ns: int, rehearse) -> list[int]:
    """Tick costs (ns) of ``ticks`` ticks at absolute deadlines: sleep, spin, (rehearse), tick."""
    costs = []
    deadline = _clock()
    for _ in range(ticks):
        deadline += period_ns
        time.sleep(max(deadline - _clock() - 150_000, 0) / 1e9)
        if rehearse is not None:
            while _clock() < deadline - lead_ns:
                pass
            rehearse()
        while _clock() < deadline:
            pass
        start = _clock()
        worker.control_tick(False)
        costs.append(_clock() - start)
        worker.after_tick()
    return costs


def _call_rows(worker: Worker, ticks: int, lead_us: float) -> list[tuple[str, str]]:
    args = worker._args
    tick = worker._simulated_tick
    nothing = entry(_nothing, args, False, math.nan)
    rows = []
    for label, fn in (("empty compiled call, back to back", nothing), ("tick entry, back to back", tick)):
        costs = []
        for _ in range(ticks):
            start = _clock()
            fn(args, False, math.nan)
            costs.append(_clock() - start)
            if fn is tick:
                worker.after_tick()
        rows.append((label, costs))
    period_ns = round(worker.period_s * 1e9)
    rehearse = getattr(worker, "rehearse", None)
    rows.append(("control_tick after a sleep, no rehearsal", _paced(worker, ticks, period_ns, 0, None)))
    if rehearse is None:
        rows.append((f"control_tick after a sleep, rehearsal {lead_us:g} us ahead", None))
    else:
        rows.append(
            (
                f"control_tick after a sleep, rehearsal {lead_us:g} us ahead",
                _paced(worker, ticks, period_ns, round(lead_us * 1e3), rehearse),
            )
        )
    out = []
    for label, costs in rows:
        if costs is None:
            out.append((label, "not in this tree"))
            continue
        p50, p99 = _quantiles_us(costs)
        verdict = "" if "back to back" in label else ("  meets the goal" if p99 <= GOAL_US else "  misses the goal")
        out.append((label, f"{p50:7.2f} / {p99:7.2f}{verdict}"))
    return out


def _run_end_ms(bench, folder: Path, ring, runs: int) -> tuple[list[float], list[float]]:
    """after_tick of each run's last tick and of the tick after it (ms)."""
    profile = Profile.model_validate({"name": "end", "reference": [{"type": "sine", "duration_s": 0.5, "amplitude": 1000, "freq_hz": 2}]})
    ending, after = [], []
    for i in range(runs):
        worker = Worker(bench, SimulatedBench(bench), folder, ring=ring)
        worker.connect()
        worker.command("start", {"run": {"profile": profile.model_dump(mode="json"), "run_id": f"end-{i}"}})
        while worker.run is not None:
            worker.control_tick(False)
            start = _clock()
            worker.after_tick()
            took = _clock() - start
            time.sleep(0.0005)
        ending.append(took / 1e6)
        worker.control_tick(False)
        start = _clock()
        worker.after_tick()
        after.append((_clock() - start) / 1e6)
    return ending, after


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--lead-us", type=float, default=30.0, help="the rehearsal's lead before the deadline (the Pacer's default)")
    args = parser.parse_args()
    bench = load_bench(ROOT / "profiles" / "benches" / "metu-2014.yaml")
    chirp = load_profile(ROOT / "profiles" / "thesis" / "force-tracking-chirp.yaml")
    ring = TraceRing.create(None, 30_000, len(SIGNALS))
    try:
        with tempfile.TemporaryDirectory() as tmp:
            worker = Worker(bench, SimulatedBench(bench), Path(tmp), ring=ring)
            worker.connect()
            worker.command("start", {"run": {"profile": chirp.model_dump(mode="json")}})
            rows = _call_rows(worker, args.ticks, args.lead_us)
            worker.command("abort")
            ending, after = _run_end_ms(bench, Path(tmp), ring, args.runs)
    finally:
        ring.close()
        ring.unlink()
    print(f"bench_tick: the tick's call from Python, {args.ticks} ticks each at 1 kHz (p50 / p99, us); goal: p99 <= {GOAL_US:g} us")
    width = max(len(label) for label, _ in rows)
    for label, value in rows:
        print(f"{label:<{width}}  {value}")
    print()
    print(f"a run's end between ticks, {args.runs} runs (median / max, ms; late by > 0.5 ms needs about 1.4 ms)")
    print(f"{'after_tick of the tick that ends the run':<{width}}  {statistics.median(ending):7.3f} / {max(ending):7.3f}")
    print(f"{'after_tick of the tick after it':<{width}}  {statistics.median(after):7.3f} / {max(after):7.3f}")


if __name__ == "__main__":
    main()

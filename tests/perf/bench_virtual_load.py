"""Benchmark of a virtual load's cost in the real-time tick: no load, a spring, a hinge table,
each also with the load-aware reference feedforward (``load_aware_ff``: the model's rate too).

Run from the repository root: ``PYTHONPATH=. .venv/bin/python tests/perf/bench_virtual_load.py [--repeat 11]``.
A worker on the simulated bench starts a run of each kind; the tick's compiled ``prepare``
(targets, the Kalman update, the load, the control command, every interlock: all the tick
computes before the write) is then called in a compiled loop on the worker's own bound
arguments, and the load model alone likewise. Medians of repeats, in ns per tick; the goal
is at most 2 us added to the tick by a built-in model.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from loadsim.bench.simulated import SimulatedBench
from loadsim.compiled import njit
from loadsim.controller import virtual_load as vload
from loadsim.physics.bench import load_bench
from loadsim.profiles import Profile
from loadsim.runtime import tick as kernel
from loadsim.runtime.worker import Worker

ROOT = Path(__file__).resolve().parents[2]
GOAL_ADDED_NS = 2000.0
CALLS = 200_000
_MOTION = {"test_article": [{"type": "sine", "duration_s": 60, "amplitude": 5, "freq_hz": 2}], "fade_in_s": 1, "fade_out_s": 1}
LOADS = {
    "none": None,
    "spring": {"model": "spring_damper_mass", "stiffness_n_per_mm": 300, "damping_n_s_per_mm": 1, "mass_kg": 5, "backlash_mm": 0.2,
               "dead_band_mm": 0.1, "max_force_n": 5000},
    "table": {"model": "hinge_table", "position_mm": [-8 + 0.25 * i for i in range(65)], "schedule_time_s": [6.0 * i for i in range(11)],
              "force_n": [[(1 + 0.1 * r) * 120 * (-8 + 0.25 * i) for i in range(65)] for r in range(11)], "rate_n_s_per_mm": 2,
              "max_force_n": 5000},
}  # fmt: skip
LOADS |= {f"{label}+ff": dict(load, load_aware_ff=True) for label, load in list(LOADS.items()) if load is not None}


@njit
def _prepare_many(a, calls):
    fired = 0
    for _ in range(calls):
        fired |= kernel.prepare(a, True, False, 0.0, False)
    return fired


@njit
def _force_many(params, table, state, calls):
    total = 0.0
    for k in range(calls):
        force_n, _, rate_n_s = vload.force_and_rate(params, table, state, 1e-4 * (k % 1000), 3.0, 0.5, 1e-3 * k)
        total += force_n + rate_n_s
    return total


def _per_call_ns(fn) -> float:
    start = time.perf_counter_ns()
    fn()
    return (time.perf_counter_ns() - start) / CALLS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=11)
    args = parser.parse_args()
    bench = load_bench(ROOT / "profiles" / "benches" / "metu-2014.yaml")
    timed = {}
    with tempfile.TemporaryDirectory() as tmp:
        workers = []
        for label, load in LOADS.items():
            profile = Profile.model_validate(
                {"name": f"bench {label}", "reference": [{"type": "hold", "duration_s": 60, "value": 0}], **_MOTION, "virtual_load": load}
            )
            worker = Worker(bench, SimulatedBench(bench), Path(tmp) / label)
            worker.connect()
            worker.command("start", {"run": {"profile": profile.model_dump(mode="json")}})
            for _ in range(1500):  # into the motion, the load acting
                worker.tick()
            params, table, state = vload.pack(profile.virtual_load)
            timed[label] = (
                lambda w=worker: _prepare_many(w._args, CALLS),
                lambda p=params, t=table, s=state: _force_many(p, t, s, CALLS),
            )
            workers.append(worker)
        samples = {label: ([], []) for label in timed}
        for round_ in range(args.repeat + 1):  # interleaved rounds, the first a warm-up
            for label, fns in timed.items():
                for fn, out in zip(fns, samples[label]):
                    ns = _per_call_ns(fn)
                    if round_:
                        out.append(ns)
        for worker in workers:
            worker.command("abort")
            while worker.run is not None:
                worker.tick()
    medians = {label: (statistics.median(tick), statistics.median(model)) for label, (tick, model) in samples.items()}
    base_ns = medians["none"][0]
    print(f"bench_virtual_load: the tick's compiled prepare with each load kind, median of {args.repeat} interleaved x {CALLS} calls")
    header = f"{'load':10} {'prepare ns':>11} {'added ns':>9} {'model ns':>9}  goal (added <= {GOAL_ADDED_NS:g} ns)"
    print(header)
    print("-" * len(header))
    for label, (tick_ns, model_ns) in medians.items():
        added = tick_ns - base_ns
        met = "-" if label == "none" else "met" if added <= GOAL_ADDED_NS else "missed"
        print(f"{label:10} {tick_ns:>11.1f} {added:>9.1f} {model_ns:>9.1f}  {met}")


if __name__ == "__main__":
    main()

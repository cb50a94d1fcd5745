"""Benchmark of a virtual load's cost in the real-time tick: no load, a spring, a hinge table,
each also with the load-aware reference feedforward (``load_aware_ff``: the model's rate too).

Run from the repository root: ``PYTHONPATH=. .venv/bin/python tests/perf/bench_virtual_load.py [--repeat 11]``.
A worker on the simulated bench starts a run of each kind; the tick's compiled ``prepare``
(targets, the Kalman update, the load, the control command, every interlock: all the tick
computes before the write) is then called in a compiled loop on the worker's own bound
arguments, and the load model alone likewise. Medians of repeats, in ns per tick; the goal
is at most 2 us added to the tick by a built-in model.

Then the loads evaluated in Python each tick: the example FMU, FMI 2.0 and 3.0 (built from
profiles/hil/fmu-src into a temporary directory), each with its load-time step cost p99 (the refusal's measure, CPU
time; budget 30 % of the period), and the per-tick cost (wall clock, median and p99 over
``EXTERNAL_CALLS`` calls) of the FMU's evaluation and of a stream's non-blocking read while a
sender on loopback sends frames at 1 kHz.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from loadsim.bench.simulated import SimulatedBench
from loadsim.compiled import njit
from loadsim.controller import virtual_load as vload
from loadsim.physics.bench import load_bench
from loadsim.profiles import FMU_DIRS_ENV, Profile
from loadsim.runtime import tick as kernel
from loadsim.runtime.external_load import COST_BUDGET_FRACTION, open_external
from loadsim.runtime.stream_sender import StreamSender
from loadsim.runtime.worker import Worker
from tests.virtual_loads import fmu_profile, free_udp_port, stream_profile

ROOT = Path(__file__).resolve().parents[2]
GOAL_ADDED_NS = 2000.0
CALLS = 200_000
EXTERNAL_CALLS = 5000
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
    _external(bench.controller.period_s)


def _evaluate_costs_us(external, pace_s: float = 0.0) -> tuple[float, float]:
    """(median, p99) in us of ``external.evaluate`` over EXTERNAL_CALLS ticks of a 5 mm, 2 Hz motion."""
    costs = np.empty(EXTERNAL_CALLS)
    for k in range(EXTERNAL_CALLS):
        t_s = k * 1e-3
        start = time.perf_counter_ns()
        external.evaluate(5 * math.sin(2 * math.pi * 2 * t_s), 0.0, 0.0, t_s)
        costs[k] = (time.perf_counter_ns() - start) / 1e3
        if pace_s:
            time.sleep(pace_s)
    return float(np.median(costs)), float(np.percentile(costs, 99))


def _fmu_costs_us(period_s: float, fmi: str) -> tuple[float, float, float]:
    """The example FMU of FMI version ``fmi``: its load-time step cost p99, and the median and p99 of its evaluation, in us."""
    with tempfile.TemporaryDirectory() as tmp:
        os.environ[FMU_DIRS_ENV] = tmp  # the FMU built here is allowed beside the library
        path = Path(tmp) / "spring-damper.fmu"
        build = [sys.executable, str(ROOT / "profiles" / "hil" / "fmu-src" / "build_fmu.py"), str(path), "--fmi", fmi]
        subprocess.run(build, check=True, capture_output=True)
        fmu = open_external(Profile.model_validate(fmu_profile(path)).virtual_load, period_s)
        try:
            return (fmu.info()["step_cost_p99_s"] * 1e6, *_evaluate_costs_us(fmu))
        finally:
            fmu.close()


def _external(period_s: float) -> None:
    fmus = {fmi: _fmu_costs_us(period_s, fmi) for fmi in ("2", "3")}
    port = free_udp_port()
    sender = StreamSender(port, lambda t: 400 * math.sin(2 * math.pi * 2 * t), duration_s=30.0)
    sender.start()
    stream = open_external(Profile.model_validate(stream_profile(port, stale_after_s=1.0)).virtual_load, period_s)
    try:
        time.sleep(0.05)
        stream_median, stream_p99 = _evaluate_costs_us(stream, pace_s=period_s)
        frames = stream.info()["frames"]
    finally:
        stream.close()
        sender.stop()
    budget_us = COST_BUDGET_FRACTION * period_s * 1e6
    print()
    print(f"loads evaluated in Python each tick, {EXTERNAL_CALLS} ticks (period {period_s * 1e6:g} us)")
    for fmi, (p99_us, fmu_median, fmu_p99) in fmus.items():
        print(f"FMI {fmi}.0 FMU load-time step cost p99 (CPU time): {p99_us:.1f} us (budget {budget_us:.0f} us)")
        print(f"FMI {fmi}.0 FMU evaluate per tick (wall clock):      median {fmu_median:.1f} us, p99 {fmu_p99:.1f} us")
    print(f"stream read per tick (wall clock):       median {stream_median:.1f} us, p99 {stream_p99:.1f} us ({frames} frames kept)")


if __name__ == "__main__":
    main()

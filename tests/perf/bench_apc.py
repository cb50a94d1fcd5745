"""The online compensators' cost in the real-time tick: the tick's compiled ``prepare`` on a worker
running a 10 Hz, 1.5 kN sine on the simulated bench with both off, amplitude-phase control (APC)
on, APC with its 2nd and 3rd harmonic cancellation (APC+H) and peak-valley control (PVC) on,
and the compensators' chained ``drive`` alone likewise (off: their early returns); ns per call,
medians of interleaved rounds (``prepare`` called in a compiled loop on the worker's own bound
arguments)."""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from loadsim.bench.simulated import SimulatedBench
from loadsim.compiled import njit
from loadsim.controller import compensator
from loadsim.physics.bench import load_bench
from loadsim.runtime import tick as kernel
from loadsim.runtime.worker import Worker

ROOT = Path(__file__).resolve().parents[2]
CALLS = 200_000
SINE = {"name": "bench compensators", "reference": [{"type": "sine", "duration_s": 60, "amplitude": 1500, "freq_hz": 10}]}


@njit
def _prepare_many(a, calls):
    fired = 0
    for _ in range(calls):
        fired |= kernel.prepare(a, True, False, 0.0, False)
    return fired


@njit
def _drive_many(s, calls):
    total = 0.0
    for k in range(calls):
        total += compensator.drive(s, 1500.0 * ((k % 100) - 50) / 50, 1400.0, 10.0, 0.001)[0]
    return total


def _per_call_ns(fn) -> float:
    start = time.perf_counter_ns()
    fn()
    return (time.perf_counter_ns() - start) / CALLS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=11)
    args = parser.parse_args()
    timed, workers = {}, []
    with tempfile.TemporaryDirectory() as tmp:
        harmonics = ["controller.amplitude_phase_control.enabled=true", "controller.amplitude_phase_control.cancel_harmonics=[2, 3]"]
        for label, overrides in (
            ("off", []),
            ("APC on", ["controller.amplitude_phase_control.enabled=true"]),
            ("APC+H on", harmonics),
            ("PVC on", ["controller.peak_valley_control.enabled=true"]),
        ):
            bench = load_bench(ROOT / "profiles" / "benches" / "metu-2014.yaml", overrides)
            worker = Worker(bench, SimulatedBench(bench), Path(tmp) / label.replace(" ", "-"))
            worker.connect()
            worker.command("start", {"run": {"profile": SINE}})
            for _ in range(1500):  # into the sine, the compensator adapting
                worker.tick()
            state = compensator.new(bench)
            timed[f"prepare, {label}"] = lambda w=worker: _prepare_many(w._args, CALLS)
            timed[f"drive alone, {label}"] = lambda s=state: _drive_many(s, CALLS)
            workers.append(worker)
        samples = {label: [] for label in timed}
        for round_ in range(args.repeat + 1):  # interleaved rounds, the first a warm-up
            for label, fn in timed.items():
                ns = _per_call_ns(fn)
                if round_:
                    samples[label].append(ns)
        for worker in workers:
            worker.command("abort")
            while worker.run is not None:
                worker.tick()
    medians = {label: statistics.median(values) for label, values in samples.items()}
    print(f"bench_apc: the online compensators in the tick, median of {args.repeat} interleaved x {CALLS} calls")
    for label, ns in medians.items():
        print(f"{label:22} {ns:>9.1f} ns")
    for name in ("APC", "APC+H", "PVC"):
        print(f"{'added by ' + name + ' on':22} {medians[f'prepare, {name} on'] - medians['prepare, off']:>9.1f} ns (prepare)")


if __name__ == "__main__":
    main()

"""Benchmark of the closed-loop prediction and the controller step; prints one table of medians.

Run from the repository root: ``.venv/bin/python tests/perf/bench_predict.py [--repeat N]``.
Not collected by pytest (the file name does not start with ``test_``).
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import numpy as np
from perfkit import median_s, print_table

from loadsim.analysis.predict import predict, run_loop
from loadsim.channels import SIGNALS
from loadsim.controller import step as control
from loadsim.controller.design import design_controller
from loadsim.physics.bench import load_bench
from loadsim.profiles import load_profile, sample_profile

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "profiles" / "benches" / "metu-2014.yaml"
THESIS = ROOT / "profiles" / "thesis"
PROFILES = ("force-tracking-chirp", "disturbance-rejection")
#: Goals: 1000x real time in-process at 1 kHz, i.e. at most 1.0 us a tick (sensors, controller, plant).
REAL_TIME_GOAL = 1000.0
TICK_GOAL_US = 1.0
HOUR_S = 3600.0


def predict_s(bench, name: str, repeat: int) -> tuple[float, float, int, float]:
    """predict() of one thesis profile, the compiled loop alone (run_loop on pre-sampled
    signals), the tick count and the simulated duration."""
    profile = load_profile(THESIS / f"{name}.yaml")
    samples = sample_profile(profile, bench.controller.period_s)
    ticks = samples.reference.shape[0]
    full_s = median_s(lambda: predict(bench, profile), repeat)
    loop_s = median_s(lambda: run_loop(bench, samples.reference, samples.test_position_mm), repeat)
    return full_s, loop_s, ticks, ticks * bench.controller.period_s


def python_step_us(bench, repeat: int, ticks: int = 20_000) -> float:
    """One controller step called from Python per tick, as the real-time worker does."""
    params = design_controller(bench)
    period_s = bench.controller.period_s
    t_s = np.arange(ticks) * period_s
    inputs = list(
        zip(
            (1000 * np.sin(2 * np.pi * 5 * t_s)).tolist(),
            (990 * np.sin(2 * np.pi * 5 * t_s - 0.1)).tolist(),
            (0.5 * np.cos(2 * np.pi * 5 * t_s)).tolist(),
            (np.round(np.sin(2 * np.pi * 1 * t_s) / 0.005) * 0.005).tolist(),
        )
    )

    def run() -> None:
        state = control.new_state()
        step = control.step
        for ref, force, spool, position in inputs:
            step(state, params, ref, force, spool, position)

    return median_s(run, repeat) / ticks * 1e6


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="timed repetitions per figure (median)")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override a bench value")
    args = parser.parse_args(argv)
    r = max(1, args.repeat)
    bench = load_bench(SHIPPED, args.set)
    period_us = bench.controller.period_s * 1e6

    rows = []
    loop_us = []
    for name in PROFILES:
        full_s, loop_s, ticks, sim_s = predict_s(bench, name, r)
        ratio = sim_s / full_s
        verdict = "meets" if ratio >= REAL_TIME_GOAL else "MISSES"
        rows.append(
            (
                f"predict {name} ({sim_s:.0f} s)",
                f"{full_s:.3f}",
                "s",
                f"{ratio:.0f}x real time ({verdict} the {REAL_TIME_GOAL:.0f}x goal); loop alone {loop_s:.3f} s",
            )
        )
        loop_us.append(loop_s / ticks * 1e6)
    tick_us = statistics.median(loop_us)
    verdict = "meets" if tick_us <= TICK_GOAL_US else "MISSES"
    rows.append(
        (
            "closed-loop tick, inside compiled loop",
            f"{tick_us:.2f}",
            "us",
            f"{verdict} the {TICK_GOAL_US:.1f} us goal; {period_us / tick_us:.0f}x real time "
            f"(sensors + controller + plant, run_loop / ticks, {bench.simulation.substeps_per_period} sub-steps)",
        )
    )
    step_us = python_step_us(bench, r)
    rows.append(
        (
            "controller step, called from Python",
            f"{step_us:.2f}",
            "us",
            f"{step_us / period_us:.2%} of tick; {step_us / tick_us:.2f}x a whole compiled tick",
        )
    )
    record = predict(bench, load_profile(THESIS / f"{PROFILES[0]}.yaml"))
    hour_rows = int(round(HOUR_S / bench.controller.period_s))
    bytes_per_row = record.samples.shape[1] * record.samples.dtype.itemsize
    assert record.samples.shape[1] == len(SIGNALS)
    hour_mb = hour_rows * bytes_per_row / 1e6
    rows.append(
        (
            "one-hour record in memory",
            f"{hour_mb:.1f}",
            "MB",
            f"{hour_rows} rows x {record.samples.shape[1]} channels x {record.samples.dtype.itemsize} B "
            f"({record.samples.dtype}); time_s not stored",
        )
    )

    overridden = f" with {', '.join(args.set)}" if args.set else ""
    print_table(f"bench_predict: median of {r} runs after warm-up, {bench.name}{overridden}", rows)


if __name__ == "__main__":
    main()

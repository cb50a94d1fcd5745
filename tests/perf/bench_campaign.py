"""Campaign throughput on local Dask clusters: samples per second on 1 and 2 worker processes,
the scaling between them (goal >= 1.8x), and the scheduling overhead per sample against the
cost of the sample's predictions in this process (goal <= 5 %). Cluster start and the
workers' warm-up (numba's cache loaded, or compiled on a cold cache) are reported apart.

On a shared machine the other processes take cores from the workers; the same samples run on
1 and 2 bare processes (a process pool, no Dask) under the same load give the scaling the
machine allowed, to read the Dask figure against.

Usage: PYTHONPATH=. .venv/bin/python tests/perf/bench_campaign.py [--samples 40] [--spec FILE]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from pathlib import Path

from loadsim.campaigns import load_campaign
from loadsim.campaigns.execute import run_campaign, run_sample, warm_up
from tests.perf.perfkit import print_table

SHIPPED = Path(__file__).resolve().parents[2] / "profiles" / "campaigns" / "thesis-tolerance.yaml"
SCALING_GOAL = 1.8
OVERHEAD_GOAL = 0.05


def _bare_run_s(campaign, processes: int) -> float:
    """Wall time of the campaign's samples on a pool of warmed processes, without Dask."""
    with ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn"), initializer=warm_up) as pool:
        list(pool.map(time.sleep, [0.5] * processes))  # every process started and warmed
        start = time.perf_counter()
        list(pool.map(partial(run_sample, campaign), range(campaign.spec.samples)))
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=40, help="samples per cluster run")
    parser.add_argument("--spec", type=Path, default=SHIPPED, help="campaign specification (default: the shipped tolerance study)")
    args = parser.parse_args()
    campaign = load_campaign(args.spec).with_samples(args.samples)
    compile_s = warm_up()
    per_sample = []
    for index in range(min(10, args.samples)):
        start = time.perf_counter()
        run_sample(campaign, index)
        per_sample.append(time.perf_counter() - start)
    sample_s = statistics.median(per_sample)
    load_before = os.getloadavg()[0]
    runs = {workers: run_campaign(campaign, workers=workers) for workers in (1, 2)}
    one, two = runs[1], runs[2]
    scaling = one.timings_s["run_s"] / two.timings_s["run_s"]
    bare = {processes: _bare_run_s(campaign, processes) for processes in (1, 2)}
    bare_scaling = bare[1] / bare[2]
    overhead = (one.timings_s["run_s"] / args.samples - sample_s) / sample_s
    rows = [
        (
            "one sample in this process (median of 10)",
            f"{sample_s * 1e3:.1f}",
            "ms",
            f"{len(campaign.profiles)} profiles checked and predicted",
        ),
        ("warm-up in this process (first call)", f"{compile_s:.2f}", "s", "numba cache loaded (compiled if cold)"),
    ]
    for workers, run in runs.items():
        t = run.timings_s
        rows += [
            (f"{workers} worker(s): cluster start", f"{t['cluster_start_s']:.2f}", "s", "excluded from throughput"),
            (f"{workers} worker(s): workers' warm-up", f"{t['warm_up_s']:.2f}", "s", "excluded from throughput"),
            (
                f"{workers} worker(s): throughput",
                f"{args.samples / t['run_s']:.2f}",
                "samples/s",
                f"{args.samples} samples, batches of {run.batch_size}",
            ),
        ]
    rows += [
        ("scaling 1 -> 2 workers", f"{scaling:.2f}", "x", f"goal >= {SCALING_GOAL}: {'met' if scaling >= SCALING_GOAL else 'NOT met'}"),
        ("bare processes, no Dask: 1 -> 2", f"{bare_scaling:.2f}", "x", "what the machine's load allowed"),
        ("Dask scaling / bare scaling", f"{scaling / bare_scaling:.2f}", "", "1.0: Dask loses nothing against bare processes"),
        (
            "scheduling overhead per sample (1 worker)",
            f"{overhead * 100:.1f}",
            "%",
            f"of a sample's predictions; goal <= {OVERHEAD_GOAL * 100:.0f} %: {'met' if overhead <= OVERHEAD_GOAL else 'NOT met'}",
        ),
    ]
    title = f"campaign on local Dask clusters ({os.cpu_count()} cores; 1-min load average {load_before:.1f} before, {os.getloadavg()[0]:.1f} after)"
    print_table(title, rows)


if __name__ == "__main__":
    main()

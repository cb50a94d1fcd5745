"""Campaign throughput on local Dask clusters: samples per second on 1 and 2 worker processes,
the scaling between them (goal >= 1.8x), and the scheduling overhead per sample (goal <= 5 %
of a sample's own work). Cluster start and the workers' warm-up (numba's cache loaded, or
compiled on a cold cache) are reported apart, never in the throughput.

The overhead is measured inside the run: the workers' busy time (worker count x the run's
wall time) less the samples' own work, timed in the workers, per sample. The scheduler, the
client and the nannies live in this process: the CPU time it takes during the run, as a share
of one core, is what it takes from the workers when they hold both cores (a figure the machine's
load does not change much, since it is CPU time, not wall time). The batch plan's own bound on
the scaling comes from the samples' times on one worker: the 2-worker makespan of the batches
handed to whichever worker is free first, against their sum (1.0 would be a perfect split). On a shared machine
the other processes take cores from the workers, so the rounds interleave the Dask runs with
the same samples on 1 and 2 bare processes (a process pool, no Dask): their scaling is what
the machine's load allowed, to read the Dask figure against. Medians over the rounds.

Usage: PYTHONPATH=. .venv/bin/python tests/perf/bench_campaign.py [--samples 40] [--rounds 3] [--spec FILE]
"""

from __future__ import annotations

import argparse
import heapq
import multiprocessing
import os
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from pathlib import Path

from perfkit import print_table

from loadsim.campaigns import load_campaign
from loadsim.campaigns.cluster import batches
from loadsim.campaigns.execute import run_campaign, run_sample, warm_up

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


def _plan_bound(times: dict[int, float], batch_size: int) -> float:
    """The scaling the 2-worker batch plan allows with these sample times (greedy: the first free worker takes the next batch)."""
    free = [0.0, 0.0]
    for batch in batches(len(times), 2, batch_size):
        heapq.heappush(free, heapq.heappop(free) + sum(times[i] for i in batch))
    return sum(times.values()) / max(free)


def _mark(marks: list[tuple[float, float]], _done: int, _total: int) -> None:
    marks.append((time.process_time(), time.perf_counter()))


def _round(campaign) -> dict[str, float]:
    figures: dict[str, float] = {}
    for workers in (1, 2):
        marks: list[tuple[float, float]] = []  # (CPU, wall) of this process at each finished batch
        run = run_campaign(campaign, workers=workers, progress=partial(_mark, marks))
        t = run.timings_s
        work_s = sum(s.compute_s for s in run.samples)
        figures |= {
            f"start_{workers}": t["cluster_start_s"],
            f"warm_{workers}": t["warm_up_s"],
            f"run_{workers}": t["run_s"],
            f"overhead_{workers}": (t["run_s"] * run.workers - work_s) / work_s,
            f"sample_{workers}": work_s / len(run.samples),
            f"batch_{workers}": run.batch_size,
            f"main_cpu_{workers}": (marks[-1][0] - marks[0][0]) / (marks[-1][1] - marks[0][1]),
        }
        if workers == 1:
            times = {sample.index: sample.compute_s for sample in run.samples}
        else:
            figures["plan_bound"] = _plan_bound(times, run.batch_size)
        figures[f"bare_{workers}"] = _bare_run_s(campaign, workers)
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=40, help="samples per run")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds of Dask and bare runs")
    parser.add_argument("--spec", type=Path, default=SHIPPED, help="campaign specification (default: the shipped tolerance study)")
    args = parser.parse_args()
    campaign = load_campaign(args.spec).with_samples(args.samples)
    load_before = os.getloadavg()[0]
    compile_s = warm_up()
    rounds = [_round(campaign) for _ in range(args.rounds)]

    def med(key: str) -> float:
        return statistics.median(r[key] for r in rounds)

    scaling = statistics.median(r["run_1"] / r["run_2"] for r in rounds)
    bare_scaling = statistics.median(r["bare_1"] / r["bare_2"] for r in rounds)
    overhead = med("overhead_1")
    rows = [("warm-up in this process (first call)", f"{compile_s:.2f}", "s", "numba cache loaded (compiled if cold)")]
    for workers in (1, 2):
        rows += [
            (f"{workers} worker(s): cluster start", f"{med(f'start_{workers}'):.2f}", "s", "excluded from throughput"),
            (f"{workers} worker(s): workers' warm-up", f"{med(f'warm_{workers}'):.2f}", "s", "excluded from throughput"),
            (
                f"{workers} worker(s): one sample's work",
                f"{med(f'sample_{workers}') * 1e3:.0f}",
                "ms",
                f"{len(campaign.profiles)} profiles checked and predicted",
            ),
            (
                f"{workers} worker(s): throughput",
                f"{args.samples / med(f'run_{workers}'):.2f}",
                "samples/s",
                f"{args.samples} samples, batches of {int(med(f'batch_{workers}'))}",
            ),
        ]
    rows += [
        ("scaling 1 -> 2 workers", f"{scaling:.2f}", "x", f"goal >= {SCALING_GOAL}: {'met' if scaling >= SCALING_GOAL else 'NOT met'}"),
        ("the batch plan's bound on it", f"{med('plan_bound'):.2f}", "x", "from the samples' times on 1 worker: the tail's idle worker"),
        ("bare processes, no Dask: 1 -> 2", f"{bare_scaling:.2f}", "x", "what the machine's load allowed"),
        ("Dask scaling / bare scaling", f"{scaling / bare_scaling:.2f}", "", "1.0: Dask loses nothing against bare processes"),
        (
            "scheduling overhead per sample (1 worker)",
            f"{overhead * 100:.1f}",
            "%",
            f"of a sample's own work; goal <= {OVERHEAD_GOAL * 100:.0f} %: {'met' if overhead <= OVERHEAD_GOAL else 'NOT met'}",
        ),
        ("scheduling overhead per sample (2 workers)", f"{med('overhead_2') * 100:.1f}", "%", "idle worker time included"),
        (
            "scheduler + client process, 2 workers",
            f"{med('main_cpu_2') * 100:.1f}",
            "% of a core",
            "CPU it takes from the two workers, from the first finished batch to the last",
        ),
        ("scheduler + client process, 1 worker", f"{med('main_cpu_1') * 100:.1f}", "% of a core", "the same with one worker"),
    ]
    title = (
        f"campaign on local Dask clusters, median of {args.rounds} rounds ({os.cpu_count()} cores; "
        f"1-min load average {load_before:.1f} before, {os.getloadavg()[0]:.1f} after)"
    )
    print_table(title, rows)


if __name__ == "__main__":
    main()

"""Benchmark of a virtual load's analysis before a run: the profile check (margins, rendered
dual-ten band, Bode plot, feasibility along the loaded motion) and then the run start's checks, in process.

Run from the repository root: ``PYTHONPATH=. .venv/bin/python tests/perf/bench_load_analysis.py [--repeat 7]``.
Each repeat checks the shipped 2 Hz 300 N/mm spring with a stiffness of its own (300 + i N/mm,
so no repeat finds an earlier one's analysis) and then judges it as a run's start does
(``server.runs.refuse_unstable_load`` and ``analysis.load_check.check_with_load`` with the run's
unchanged controller settings). Medians in s; the start shares the check's analysis
(``analysis.rendered.load_analysis``) and repeats only the feasibility's noise-free prediction.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from loadsim.analysis.load_check import check_with_load
from loadsim.physics.bench import load_bench
from loadsim.profiles import load_profile
from loadsim.runtime.runspec import controller_settings
from loadsim.server.profiles import feasibility
from loadsim.server.runs import refuse_unstable_load

ROOT = Path(__file__).resolve().parents[2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    bench = load_bench(ROOT / "profiles" / "benches" / "metu-2014.yaml")
    run_bench = bench.model_copy(update={"controller": controller_settings(bench, {})})
    base = load_profile(ROOT / "profiles" / "hil" / "spring-300n-per-mm-2hz.yaml")
    checks_s, starts_s = [], []
    for i in range(args.repeat + 1):  # the first warms numba and scipy up
        profile = base.model_copy(update={"virtual_load": base.virtual_load.model_copy(update={"stiffness_n_per_mm": 300 + i})})
        started = time.perf_counter()
        feasibility(bench, profile, 0.0)
        checked = time.perf_counter()
        refuse_unstable_load(run_bench, profile.virtual_load)
        check_with_load(run_bench, profile)
        if i:
            checks_s.append(checked - started)
            starts_s.append(time.perf_counter() - checked)
    print(f"{'profile check (analysis, band, Bode, locus)':44} {statistics.median(checks_s):8.3f} s")
    print(f"{'run start: load refusal and feasibility':44} {statistics.median(starts_s):8.3f} s")
    print(f"{'check + start':44} {statistics.median(c + s for c, s in zip(checks_s, starts_s)):8.3f} s  (median of {args.repeat})")


if __name__ == "__main__":
    main()

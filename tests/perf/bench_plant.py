"""Benchmark of the nonlinear plant and the analysis figures; prints one table of medians.

Run from the repository root: ``.venv/bin/python tests/perf/bench_plant.py [--repeat N]``.
Not collected by pytest (the file name does not start with ``test_``).
"""

from __future__ import annotations

import argparse
import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
from perfkit import median_s, print_table

from loadsim.physics import linear, plant
from loadsim.physics.bench import load_bench

ROOT = Path(__file__).resolve().parents[2]
BENCHES = ROOT / "profiles" / "benches"
SHIPPED = BENCHES / "metu-2014.yaml"
FREE_PISTON = BENCHES / "metu-2014-free-piston.yaml"

#: Linearise and compute Table 4-2 for both directions, in a fresh interpreter (imports included).
_ANALYZE_SNIPPET = f"""
from pathlib import Path
from loadsim.physics import linear
from loadsim.physics.bench import load_bench
bench = load_bench(Path({str(SHIPPED)!r}))
for d in linear.DIRECTIONS:
    linear.closed_loop_figures(linear.linearise(bench, d), bench.controller.kp_v_per_n)
"""


def python_step_us(repeat: int, overrides: list[str], ticks: int = 20_000) -> float:
    """One 1 ms step called from Python, once per tick, as the real-time worker does."""
    bench = load_bench(SHIPPED, overrides)
    params = plant.plant_params(bench)
    period_s = bench.controller.period_s
    substeps = bench.simulation.substeps_per_period
    work = plant.new_workspace()
    x = plant.initial_state(bench)
    command_v = 0.5 * np.sin(2 * np.pi * 5 * np.arange(ticks) * period_s)
    commands = command_v.tolist()

    def run() -> None:
        for u in commands:
            plant.step(x, u, 0.0, 0.0, params, period_s, substeps, work)

    return median_s(run, repeat) / ticks * 1e6


def _open_loop_case(duration_s: float, overrides: list[str]) -> tuple[object, np.ndarray, np.ndarray]:
    """Free piston, 3 V 1 Hz sine; starts 3 mm off the retraction stop so 60 cycles stay in stroke."""
    bench = load_bench(FREE_PISTON, overrides)
    n = int(round(duration_s / bench.controller.period_s))
    t_s = np.arange(n) * bench.controller.period_s
    x0 = plant.initial_state(bench)
    x0[plant.X_P] = -0.97 * bench.half_stroke_mm  # 60 x 2.9 mm drift + a 22 mm swing: ends at ~+95 mm
    return bench, 3.0 * np.sin(2 * np.pi * 1.0 * t_s), x0


def open_loop_s(repeat: int, overrides: list[str], duration_s: float = 60.0) -> tuple[float, int]:
    """Wall time of simulate_open_loop over ``duration_s`` of plant time, and its step count."""
    bench, command_v, x0 = _open_loop_case(duration_s, overrides)
    return median_s(lambda: plant.simulate_open_loop(bench, command_v, x0=x0), repeat), command_v.size


def analyze_in_process_s(repeat: int) -> float:
    """linearise + closed_loop_figures for both directions, modules already imported."""
    bench = load_bench(SHIPPED)

    def run() -> None:
        for d in linear.DIRECTIONS:
            linear.closed_loop_figures(linear.linearise(bench, d), bench.controller.kp_v_per_n)

    return median_s(run, repeat)


def analyze_fresh_interpreter_s(repeat: int) -> float:
    """The same figures in a new Python process: interpreter start and imports included."""
    cmd = [sys.executable, "-c", _ANALYZE_SNIPPET]
    return median_s(lambda: subprocess.run(cmd, check=True, cwd=ROOT), repeat)


def analyze_cli_s(repeat: int) -> tuple[float | None, str]:
    """``loadsim analyze --json`` as a subprocess, or None and why it was skipped."""
    exe = Path(sys.executable).with_name("loadsim")
    if not exe.exists():
        found = shutil.which("loadsim")
        if found is None:
            return None, "no loadsim executable"
        exe = Path(found)
    if importlib.util.find_spec("loadsim.cli") is None or importlib.util.find_spec("loadsim.cli.main") is None:
        return None, "loadsim.cli.main not present yet"
    cmd = [str(exe), "analyze", "--json"]
    probe = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if probe.returncode != 0:
        last = (probe.stderr.strip().splitlines() or ["?"])[-1]
        return None, f"exit {probe.returncode}: {last[:60]}"
    return median_s(lambda: subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True), repeat, warmup=0), ""


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="timed repetitions per figure (median)")
    parser.add_argument(
        "--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override a bench value of the plant figures"
    )
    args = parser.parse_args(argv)
    r = max(1, args.repeat)
    period_us = load_bench(SHIPPED).controller.period_s * 1e6

    step_py_us = python_step_us(r, args.set)
    sim_s, steps = open_loop_s(r, args.set)
    step_loop_us = sim_s / steps * 1e6
    plant_time_s = steps * load_bench(FREE_PISTON).controller.period_s
    an_s = analyze_in_process_s(r)
    an_fresh_s = analyze_fresh_interpreter_s(max(1, r // 2))
    cli_s, cli_note = analyze_cli_s(max(1, r // 2))

    rows = [
        ("plant step, called from Python", f"{step_py_us:.2f}", "us", f"{step_py_us / period_us:.2%} of the 1 ms tick"),
        (
            "plant step, inside compiled loop",
            f"{step_loop_us:.2f}",
            "us",
            f"{step_loop_us / period_us:.2%} of tick; Python call {step_py_us / step_loop_us:.1f}x",
        ),
        ("open loop 60 s (free piston, 3 V 1 Hz)", f"{sim_s:.3f}", "s", f"{plant_time_s / sim_s:.0f}x real time"),
        ("analyze figures, imports excluded", f"{an_s * 1e3:.1f}", "ms", "linearise + closed_loop_figures, ext+ret"),
        ("analyze figures, imports included", f"{an_fresh_s * 1e3:.0f}", "ms", f"{an_fresh_s / an_s:.0f}x excluded (new interpreter)"),
    ]
    if cli_s is None:
        rows.append(("loadsim analyze --json (subprocess)", "-", "", f"skipped: {cli_note}"))
    else:
        rows.append(
            ("loadsim analyze --json (subprocess)", f"{cli_s * 1e3:.0f}", "ms", f"{cli_s / an_fresh_s:.2f}x imports-included figures")
        )

    overridden = f"; plant figures with {', '.join(args.set)}" if args.set else ""
    print_table(f"bench_plant: median of {r} runs after warm-up (fresh-interpreter lines: {max(1, r // 2)}){overridden}", rows)


if __name__ == "__main__":
    main()

"""Benchmark of the real-time loop: 60 s paced at 1 kHz (or ``--period-s``) through the worker on the simulated bench.

Run from the repository root: ``.venv/bin/python tests/perf/bench_worker.py [--duration-s 60] [--period-s 0.00025]``.
Prints period jitter, late ticks and tick cost with real-time privileges requested (as
``loadsim run`` does) and without them, measured in one run of each, then each run's tick
cost broken down by part: the compiled kernel (inside the tick), the worker's Python
between ticks and its journal flushes (both after the tick's write, off its deadline).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
GOALS = "goals: p99 jitter <= 100 us, <= 0.1 % of ticks late by > 0.5 ms, tick cost p99 <= 20 us"
TICK_COST_GOAL_US = 20.0


def _profile(duration_s: float, folder: Path) -> Path:
    path = folder / "bench-worker.yaml"
    path.write_text(
        "name: worker benchmark, 1 kN chirp\n"
        "fade_in_s: 1\nfade_out_s: 1\n"
        f"reference:\n  - {{type: chirp, duration_s: {duration_s}, amplitude: 1000, start_hz: 0.1, end_hz: 15}}\n"
    )
    return path


def _run(profile: Path, realtime: bool, folder: Path, period_s: float, apc: bool, harmonics: bool) -> dict:
    args = [sys.executable, "-m", "loadsim.cli.main", "run", str(profile), "--json", "--journal-dir", str(folder)]
    args += ["--set", f"controller.period_s={period_s!r}"]
    if apc:
        args += ["--set", "controller.amplitude_phase_control.enabled=true"]
    if harmonics:
        args += ["--set", "controller.amplitude_phase_control.cancel_harmonics=[2, 3]"]
    if not realtime:
        args.append("--no-realtime")
    out = subprocess.run(args, capture_output=True, text=True, timeout=3600)
    if out.returncode not in (0, 1):
        raise SystemExit(out.stderr)
    return json.loads(out.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=60.0)
    parser.add_argument("--period-s", type=float, default=0.001, help="control period (default 0.001: 1 kHz; 0.00025: 4 kHz)")
    parser.add_argument("--apc", action="store_true", help="with amplitude-phase control on (the chirp is a sweep it follows)")
    parser.add_argument("--harmonics", action="store_true", help="with --apc: its 2nd and 3rd harmonic cancellation too")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        profile = _profile(args.duration_s, folder)
        results = {
            label: _run(profile, realtime, folder, args.period_s, args.apc, args.harmonics)
            for label, realtime in (("realtime", True), ("plain", False))
        }
    rate = f"{1 / args.period_s / 1000:g} kHz (period {args.period_s * 1e6:g} us)"
    apc = (", amplitude-phase control on" + (" with harmonic cancellation" if args.harmonics else "")) if args.apc else ""
    print(f"bench_worker: {args.duration_s:g} s chirp paced at {rate} on the simulated bench{apc}; {GOALS}")
    header = f"{'mode':10} {'end':6} {'ticks':>7} {'jit p50':>8} {'jit p99':>8} {'jit max':>9} {'late':>6} {'late %':>7} {'cost p50':>9} {'cost p99':>9}  privileges"
    print(header)
    print("-" * len(header))
    for label, result in results.items():
        t = result["timing"]
        jitter, cost = t["period_jitter_us"], t["tick_cost_us"]
        late_pct = 100 * t["late_ticks"] / max(t["ticks"], 1)
        granted = ", ".join(f"{v}" for v in (result.get("realtime") or {}).values()) or "none requested"
        print(
            f"{label:10} {result['end_state']:6} {t['ticks']:>7} {jitter['p50']:>6.1f}us {jitter['p99']:>6.1f}us "
            f"{jitter['max']:>7.0f}us {t['late_ticks']:>6} {late_pct:>6.3f}% {cost['p50']:>7.1f}us {cost['p99']:>7.1f}us  {granted}"
        )
    print()
    print(f"tick cost by part (us, p50 / p99 / max; goal: tick cost p99 <= {TICK_COST_GOAL_US:g} us)")
    header = f"{'mode':10} {'tick cost':>18} {'kernel (in tick)':>22} {'between ticks':>22} {'flush (per flush)':>22}  goal"
    print(header)
    print("-" * len(header))
    for label, result in results.items():
        t = result["timing"]
        cost, parts = t["tick_cost_us"], t["breakdown_us"]
        flushes = "-" if parts["flush"] is None else f"{_triple(parts['flush'])}"
        met = "met" if cost["p99"] <= TICK_COST_GOAL_US else "missed"
        print(
            f"{label:10} {cost['p50']:>8.1f} / {cost['p99']:>7.1f} {_triple(parts['kernel']):>22} {_triple(parts['between']):>22} "
            f"{flushes:>22}  {met}"
        )


def _triple(p: dict) -> str:
    return f"{p['p50']:.1f} / {p['p99']:.1f} / {p['max']:.0f}"


if __name__ == "__main__":
    main()

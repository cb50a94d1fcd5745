"""Benchmark of the ``loadsim`` command's start: whole processes, as a user runs them.

Run from the repository root: ``.venv/bin/python tests/perf/bench_cli.py [--repeat N]``.
Each command runs once untimed (numba's cache warm), then ``--repeat`` times; the table gives
the median wall time beside its goal and the median CPU time (user + system) of the child,
which a loaded machine inflates less. The package's bytecode is written first, as the install
does (``make`` runs compileall), so ``PYTHONDONTWRITEBYTECODE`` in the environment does not add
the compilation of its modules to every start. Not collected by pytest.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

from perfkit import print_table

ROOT = Path(__file__).resolve().parents[2]
CHIRP = ROOT / "profiles" / "thesis" / "force-tracking-chirp.yaml"
#: (label, arguments, goal in s)
COMMANDS = (
    ("loadsim --help", ["--help"], 0.2),
    ("loadsim simulate force-tracking-chirp (60 s)", ["simulate", str(CHIRP)], 1.0),
)


def _entry_point() -> list[str]:
    """The installed ``loadsim`` script beside this interpreter, else ``python -m``."""
    script = Path(sys.executable).with_name("loadsim")
    found = script if script.exists() else shutil.which("loadsim")
    return [str(found)] if found else [sys.executable, "-m", "loadsim.cli.main"]


def _run_s(cmd: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds of one run of ``cmd`` (the CPU time of this child alone)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL, env=os.environ)
    wall_s = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall_s, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="timed runs per command (median)")
    args = parser.parse_args(argv)
    r = max(1, args.repeat)
    entry = _entry_point()
    package = Path(importlib.util.find_spec("loadsim").origin).parent  # the one the commands import
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(package)], check=True, stdout=subprocess.DEVNULL)
    rows = []
    for label, arguments, goal_s in COMMANDS:
        cmd = entry + arguments
        _run_s(cmd)  # warm: numba's cache, the page cache
        runs = [_run_s(cmd) for _ in range(r)]
        wall_s = statistics.median(w for w, _ in runs)
        cpu_s = statistics.median(c for _, c in runs)
        verdict = "meets" if wall_s <= goal_s else "MISSES"
        rows.append((label, f"{wall_s:.3f}", "s", f"{verdict} the {goal_s:g} s goal; CPU {cpu_s:.3f} s"))
    print_table(f"bench_cli: median of {r} whole processes after one warm-up ({Path(entry[0]).name})", rows)


if __name__ == "__main__":
    main()

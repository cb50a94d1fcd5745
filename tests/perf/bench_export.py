"""Benchmark of the exports of a one-hour run: wall time, output size and peak memory per format.

Run from the repository root: ``.venv/bin/python tests/perf/bench_export.py [--duration-s 3600]``.
Builds a fresh SQLite database holding one simulated run (the predicted record of the thesis
profile force-tracking-chirp, repeated with consecutive ticks, stored in 1000-row chunks as
the recorder stores them), then exports it through the code the route uses
(:func:`loadsim.exports.export_stream`), each format in a fresh subprocess, and renders its
HTML report (:func:`loadsim.reports.run_sections`) the same way. Peak memory is the
subprocess's ``ru_maxrss``; the baseline is its resident size just before the export started
(the current RSS with the interpreter, the export's imports and the run's row loaded), so
"export peak" is what the export added.
Goal (measured, not asserted): every format well below 1 GiB for a one-hour run.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

# Imports are inside the functions: Linux keeps ru_maxrss across fork and exec, so the parent
# stays small and the database is built in a subprocess of its own.
ROOT = Path(__file__).resolve().parents[2]
PROFILE = ROOT / "profiles" / "thesis" / "force-tracking-chirp.yaml"
RUN_ID = "bench-export-run"
MIB = 1024 * 1024
FORMATS = ("csv", "mat", "h5")  # loadsim.exports.FORMATS, checked in measure()


def build(url: str, duration_s: float) -> tuple[int, int, float]:
    """Store the simulated run; its row and channel counts and the seconds that took."""
    import numpy as np
    from sqlalchemy.orm import Session

    from loadsim.analysis.predict import predict
    from loadsim.channels import CHANNELS
    from loadsim.physics.bench import load_bench
    from loadsim.profiles import load_profile
    from loadsim.server.recorder import CHUNK_ROWS
    from loadsim.storage.chunks import encode_rows
    from loadsim.storage.db import make_engine, upgrade_to_head
    from loadsim.storage.models import Bench, BenchConfigVersion, Run, TraceChunk

    started = time.perf_counter()
    bench, profile = load_bench(), load_profile(PROFILE)
    record = predict(bench, profile)
    total = int(round(duration_s / bench.controller.period_s))
    upgrade_to_head(url)
    engine = make_engine(url)
    with Session(engine) as session:
        hardware = Bench(name="benchmark bench")
        session.add(hardware)
        session.flush()
        config = BenchConfigVersion(bench_id=hardware.id, version=1, config=bench.model_dump(mode="json"))
        session.add(config)
        session.flush()
        now = datetime.now(UTC)
        session.add(Run(
            id=RUN_ID, bench_id=hardware.id, bench_config_version_id=config.id, state="done", profile_name=profile.name,
            started_at=now, ended_at=now, bench_snapshot=bench.model_dump(mode="json"), controller=bench.controller.model_dump(mode="json"),
            profile_snapshot=profile.model_dump(mode="json"), limits={}, period_s=bench.controller.period_s, channels=list(CHANNELS),
            samples=total, duration_s=total * bench.controller.period_s,
        ))  # fmt: skip
        session.commit()
        for start in range(0, total, CHUNK_ROWS):
            rows = record.samples[np.arange(start, min(start + CHUNK_ROWS, total)) % len(record)]
            session.add(TraceChunk(run_id=RUN_ID, first_tick=start, rows=len(rows), data=encode_rows(rows)))
            if start % (100 * CHUNK_ROWS) == 0:
                session.commit()
        session.commit()
    engine.dispose()
    return total, len(CHANNELS), time.perf_counter() - started


def _maxrss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB on Linux


def _rss_bytes() -> int:
    return int(Path("/proc/self/statm").read_text().split()[1]) * resource.getpagesize()


def measure(url: str, what: str) -> dict:
    """In this (fresh) process: export ``what`` (a format, or ``report``), counting its bytes."""
    from sqlalchemy.orm import Session

    from loadsim import exports
    from loadsim.storage.db import make_engine
    from loadsim.storage.models import Run

    assert exports.FORMATS == FORMATS, exports.FORMATS
    if what == "report":
        from loadsim.reports import render_page, run_sections
    engine = make_engine(url)
    with Session(engine) as session:
        run = session.get(Run, RUN_ID)
        baseline = _rss_bytes()
        started = time.perf_counter()
        if what == "report":
            size = len(render_page(f"Run {run.profile_name}", run_sections(session, run)).encode())
        else:
            size = sum(len(block) for block in exports.export_stream(engine, run, what))
        wall_s = time.perf_counter() - started
    return {"what": what, "wall_s": wall_s, "size_bytes": size, "baseline_bytes": baseline, "peak_bytes": _maxrss_bytes()}


def _child(arguments: list[str]):
    """Run this script with ``arguments`` in a fresh process; its last output line, as JSON."""
    child = subprocess.run([sys.executable, __file__, *arguments], capture_output=True, text=True)
    if child.returncode:
        raise SystemExit(f"{' '.join(arguments[:2])} failed:\n{child.stderr[-3000:]}")
    return json.loads(child.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=3600.0, help="simulated run length (default: one hour)")
    parser.add_argument("--build", action="store_true", help=argparse.SUPPRESS)  # the subprocesses' parts
    parser.add_argument("--measure", choices=[*FORMATS, "report"], help=argparse.SUPPRESS)
    parser.add_argument("--database-url", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.build:
        print(json.dumps(build(args.database_url, args.duration_s)))
        return
    if args.measure:
        print(json.dumps(measure(args.database_url, args.measure)))
        return
    from perfkit import print_table

    with tempfile.TemporaryDirectory(prefix="loadsim-bench-export-") as folder:
        url = f"sqlite:///{Path(folder) / 'loadsim.db'}"
        rows, channels, build_s = _child(["--build", "--duration-s", str(args.duration_s), "--database-url", url])
        db_mib = (Path(folder) / "loadsim.db").stat().st_size / MIB
        table = [("run stored", f"{build_s:.1f}", "s", f"{rows} rows x {channels} channels, database {db_mib:.0f} MiB")]
        for what in (*FORMATS, "report"):
            m = _child(["--measure", what, "--database-url", url])
            table += [
                (f"{what}: wall time", f"{m['wall_s']:.1f}", "s", f"{rows / m['wall_s'] / 1e6:.2f} M rows/s"),
                (f"{what}: output size", f"{m['size_bytes'] / MIB:.0f}", "MiB", ""),
                (f"{what}: peak RSS", f"{m['peak_bytes'] / MIB:.0f}", "MiB",
                 f"baseline {m['baseline_bytes'] / MIB:.0f} MiB, export peak +{(m['peak_bytes'] - m['baseline_bytes']) / MIB:.0f} MiB (goal < 1024)"),
            ]  # fmt: skip
    print_table(f"Exports of a {args.duration_s:g} s run at 1 kHz (one measurement each, fresh process per format)", table)


if __name__ == "__main__":
    main()

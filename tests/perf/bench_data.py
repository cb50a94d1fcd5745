"""Benchmark of ``GET /runs/{id}/data`` on a stored 60 s run: latency and the peaks it keeps.

Run from the repository root: ``PYTHONPATH=. .venv/bin/python tests/perf/bench_data.py [--repeat 20]``.
Starts its own ``loadsim serve`` (SQLite, tests/api/live.py), stores in its database the
predicted record of the thesis profile force-tracking-chirp (60 s at 1 kHz, 1000-row chunks as
the recorder stores them), then times ``/data?max_points=2000`` over HTTP (median) for every
channel, for the run page's six channels and for a 10 s range, and prints how far each channel's
returned maximum and minimum fall short of the full-rate ones (0 when every channel keeps its
own extremes).
"""

from __future__ import annotations

import argparse
import tempfile
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from loadsim.analysis.predict import predict
from loadsim.channels import CHANNELS, SIGNALS
from loadsim.physics.bench import load_bench
from loadsim.profiles import load_profile
from loadsim.server.recorder import CHUNK_ROWS
from loadsim.storage.chunks import encode_rows
from loadsim.storage.db import make_engine
from loadsim.storage.models import Bench, BenchConfigVersion, Run, TraceChunk
from tests.api.live import LiveServer
from tests.perf.perfkit import median_s, print_table

ROOT = Path(__file__).resolve().parents[2]
PROFILE = ROOT / "profiles" / "thesis" / "force-tracking-chirp.yaml"
RUN_ID = "bench-data-run"
PATH = f"/runs/{RUN_ID}/data"
PAGE_CHANNELS = "force_n,force_ref_n,command_v,spool_v,test_position_mm,test_setpoint_mm"  # frontend/runs.js


def store(url: str) -> np.ndarray:
    """Store the predicted 60 s chirp as a finished run; its samples."""
    bench, profile = load_bench(), load_profile(PROFILE)
    samples = predict(bench, profile).samples
    engine = make_engine(url)
    with Session(engine) as session:
        hardware = session.scalars(select(Bench)).first()
        config = session.scalars(select(BenchConfigVersion).where(BenchConfigVersion.bench_id == hardware.id)).first()
        now = datetime.now(UTC)
        session.add(Run(
            id=RUN_ID, bench_id=hardware.id, bench_config_version_id=config.id, state="done", profile_name=profile.name,
            started_at=now, ended_at=now, bench_snapshot=bench.model_dump(mode="json"), controller=bench.controller.model_dump(mode="json"),
            profile_snapshot=profile.model_dump(mode="json"), limits={}, period_s=bench.controller.period_s, channels=list(CHANNELS),
            samples=len(samples), duration_s=len(samples) * bench.controller.period_s,
        ))  # fmt: skip
        session.flush()
        for start in range(0, len(samples), CHUNK_ROWS):
            rows = samples[start : start + CHUNK_ROWS]
            session.add(TraceChunk(run_id=RUN_ID, first_tick=start, rows=len(rows), data=encode_rows(rows)))
        session.commit()
    engine.dispose()
    return samples


def extremes_lost(samples: np.ndarray, data: dict) -> dict[str, float]:
    """Per channel: how far the returned maximum and minimum fall short of the full-rate ones."""
    errors = {}
    for name, values in data["channels"].items():
        full, shown = samples[:, SIGNALS.index(name)].astype(np.float64), np.asarray(values)
        errors[name] = float(max(full.max() - shown.max(), shown.min() - full.min()))
    return errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="loadsim-bench-data-") as folder:
        url = f"sqlite:///{Path(folder) / 'loadsim.db'}"
        server = LiveServer(Path(folder) / "data", url).start()
        try:
            samples = store(url)
            with server.client(server.admin_token()) as http:
                table = []
                for label, params in (
                    ("all channels", {"max_points": 2000}),
                    ("run page's 6 channels", {"max_points": 2000, "channels": PAGE_CHANNELS}),
                    ("all channels, 20..30 s", {"max_points": 2000, "start_s": 20, "end_s": 30}),
                ):
                    data = http.get(PATH, params=params).json()
                    wall_s = median_s(lambda params=params: http.get(PATH, params=params).raise_for_status(), args.repeat)
                    table.append((f"/data {label}", f"{wall_s * 1e3:.1f}", "ms", f"{len(data['time_s'])} points of {data['samples']}"))
                data = http.get(PATH, params={"max_points": 2000}).json()
                full_cmd = samples[:, SIGNALS.index("command_v")]
                table.append(
                    (
                        "command_v peak: full rate / /data",
                        f"{full_cmd.max():.2f}",
                        "V",
                        f"/data shows {max(data['channels']['command_v']):.2f} V",
                    )
                )
                errors = extremes_lost(samples, data)
                table.append(("overall extremes lost (worst channel)", f"{max(errors.values()):.3g}", "", max(errors, key=errors.get)))
        finally:
            server.stop()
    print_table(f"GET /runs/{{id}}/data on a stored {len(samples) / 1000:g} s run (median of {args.repeat})", table)


if __name__ == "__main__":
    main()

"""Exports (CSV, MAT, HDF5) and the HTML report of a run stored in a real database.

The run is a predicted record of a short chirp, stored in chunks as the recorder stores them;
tests taking ``stored`` run on SQLite and PostgreSQL (tests/db.py).
"""

from __future__ import annotations

import io
import json
import re
import tempfile
from datetime import UTC, datetime, timedelta
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
from sqlalchemy import delete
from sqlalchemy.orm import Session

import loadsim
from loadsim.analysis.metric_registry import VIRTUAL_LOAD_METRICS
from loadsim.analysis.metrics import run_metrics, virtual_load_metrics
from loadsim.analysis.predict import predict
from loadsim.analysis.rendered import load_analysis
from loadsim.channels import CHANNELS, SIGNALS, UNITS
from loadsim.exports import FORMATS, export_stream, h5file
from loadsim.exports.matfile import MATLAB_NAME
from loadsim.exports.metadata import run_metadata
from loadsim.jsonsafe import finite_or_none
from loadsim.physics.bench import load_bench
from loadsim.profiles import Profile, load_profile
from loadsim.reports import render_page, run_sections
from loadsim.reports.run import actuator_force_n
from loadsim.server.recorder import CHUNK_ROWS
from loadsim.storage.chunks import encode_rows
from loadsim.storage.models import Bench, BenchConfigVersion, Run, RunEvent, TraceChunk, User
from loadsim.storage.traces import counted_chunks, decimate
from tests.conftest import REPO
from tests.extremes import assert_every_bucket_extreme

T0 = datetime(2026, 3, 1, 8, 0, 0, tzinfo=UTC)
PROFILE = {
    "name": "export chirp",
    "fade_in_s": 0.5,
    "fade_out_s": 0.5,
    "reference": [{"type": "chirp", "duration_s": 8, "amplitude": 1000, "start_hz": 0.5, "end_hz": 12}],
}


@pytest.fixture(scope="module")
def record():
    bench = load_bench()
    return bench, predict(bench, Profile.model_validate(PROFILE))


def _store(
    engine,
    bench,
    samples: np.ndarray | None,
    name: str = PROFILE["name"],
    run_id: str = "run-export",
    profile: dict = PROFILE,
    metrics=None,
) -> Run:
    """A finished run with ``samples`` stored in recorder-sized chunks from tick 0, and two events."""
    with Session(engine, expire_on_commit=False) as session:
        operator = User(username="olga", password_hash="x", role="operator")
        hardware = Bench(name="test bench")
        session.add_all([operator, hardware])
        session.flush()
        config = BenchConfigVersion(bench_id=hardware.id, version=3, config=bench.model_dump(mode="json"))
        session.add(config)
        session.flush()
        n = 0 if samples is None else len(samples)
        run = Run(
            id=run_id, bench_id=hardware.id, bench_config_version_id=config.id, operator_id=operator.id, state="done",
            profile_name=name, started_at=T0, ended_at=T0 + timedelta(seconds=10), bench_snapshot=bench.model_dump(mode="json"),
            controller=bench.controller.model_dump(mode="json"), profile_snapshot={**profile, "name": name}, limits={"max_force_n": 9000.0},
            period_s=bench.controller.period_s, channels=list(CHANNELS), samples=n, duration_s=n * bench.controller.period_s,
            timing={"period_p99_us": 12.5, "late_ticks": 0}, metrics=metrics or {"rms_error_n": 41.5, "gain_db_at_hz": {"10": -0.4}},
            software_version="0.0.9",
        )  # fmt: skip
        session.add(run)
        for start in range(0, n, CHUNK_ROWS):
            rows = samples[start : start + CHUNK_ROWS]
            session.add(TraceChunk(run_id=run.id, first_tick=start, rows=len(rows), data=encode_rows(rows)))
        session.add_all([
            RunEvent(run_id=run.id, tick=0, kind="state", body={"kind": "state", "state": "running", "run_tick": 0}),
            RunEvent(run_id=run.id, tick=max(n - 1, 0), kind="interlock", body={"kind": "interlock", "name": "<b>force</b>"}),
        ])  # fmt: skip
        session.commit()
        return run


@pytest.fixture
def stored(migrated_engine, record):
    bench, predicted = record
    return migrated_engine, _store(migrated_engine, bench, predicted.samples), predicted


def _bytes(engine, run, fmt: str) -> bytes:
    return b"".join(export_stream(engine, run, fmt))


def _file(engine, run, fmt: str, folder: Path) -> Path:
    path = folder / f"run.{fmt}"
    path.write_bytes(_bytes(engine, run, fmt))
    return path


def test_channel_and_metadata_names_are_matlab_identifiers(stored):
    engine, run, _ = stored
    for name in [*CHANNELS, "units", "run", *run_metadata(engine, run)]:
        assert MATLAB_NAME.fullmatch(name) and len(name) <= 63, name


def test_csv_is_the_record_as_csv(stored, tmp_path):
    engine, run, predicted = stored
    predicted.write(tmp_path / "predicted.csv")  # the record's own CSV writer, one table at once
    exported = _bytes(engine, run, "csv")
    assert exported == (tmp_path / "predicted.csv").read_bytes()
    header, _, body = exported.decode().partition("\n")
    assert header.split(",") == list(CHANNELS)
    assert np.loadtxt(io.StringIO(body), delimiter=",").shape == (len(predicted), len(CHANNELS))


def test_mat_loads_with_scipy_and_equals_the_stored_samples(stored, tmp_path):
    engine, run, predicted = stored
    mat = scipy.io.loadmat(_file(engine, run, "mat", tmp_path), squeeze_me=True, chars_as_strings=True)
    for index, name in enumerate(SIGNALS):
        assert mat[name].dtype == np.float64
        np.testing.assert_array_equal(mat[name], predicted.samples[:, index].astype(np.float64))
    np.testing.assert_array_equal(mat["time_s"], np.arange(len(predicted)) * run.period_s)
    units = mat["units"]
    assert {name: str(units[name]) for name in CHANNELS} == UNITS
    meta = mat["run"]
    assert str(meta["id"]) == run.id and str(meta["profile_name"]) == PROFILE["name"] and str(meta["state"]) == "done"
    assert float(meta["period_s"]) == run.period_s and int(meta["samples"]) == len(predicted)
    assert (
        str(meta["software_version"]) == "0.0.9"
        and str(meta["exported_by"]) == f"loadsim {loadsim.__version__}"
        and int(meta["bench_config_version"]) == 3
    )
    assert str(meta["started_at"]) == T0.isoformat()
    assert json.loads(str(meta["controller_json"])) == run.controller
    assert json.loads(str(meta["metrics_json"])) == run.metrics


def test_mat_variables_are_columns(stored, tmp_path):
    engine, run, predicted = stored
    mat = scipy.io.loadmat(_file(engine, run, "mat", tmp_path))
    assert mat["force_n"].shape == (len(predicted), 1) and mat["time_s"].shape == (len(predicted), 1)


@pytest.mark.parametrize("block_rows", [2500, 16384])  # blocks across the stored chunks' bounds, and one
def test_h5_loads_with_h5py_and_equals_the_stored_samples(stored, tmp_path, monkeypatch, block_rows):
    engine, run, predicted = stored
    monkeypatch.setattr(h5file, "H5_CHUNK_ROWS", block_rows)
    with h5py.File(_file(engine, run, "h5", tmp_path), "r") as h5:
        assert set(h5) == set(CHANNELS)
        for index, name in enumerate(SIGNALS):
            dataset = h5[name]
            assert dataset.compression == "gzip" and dataset.chunks == (block_rows,)
            assert dataset.attrs["units"] == UNITS[name]
            np.testing.assert_array_equal(dataset[:].astype(np.float64), predicted.samples[:, index].astype(np.float64))
        np.testing.assert_array_equal(h5["time_s"][:], np.arange(len(predicted)) * run.period_s)
        assert h5["time_s"].attrs["units"] == "s"
        attrs = dict(h5.attrs)
        assert attrs["id"] == run.id and attrs["profile_name"] == PROFILE["name"] and attrs["period_s"] == run.period_s
        assert (
            attrs["software_version"] == "0.0.9"
            and attrs["exported_by"] == f"loadsim {loadsim.__version__}"
            and attrs["samples"] == len(predicted)
        )
        assert attrs["started_at"] == T0.isoformat() and attrs["ended_at"] == (T0 + timedelta(seconds=10)).isoformat()
        assert json.loads(attrs["controller_json"]) == run.controller and json.loads(attrs["limits_json"]) == run.limits


@pytest.mark.parametrize("fmt", FORMATS)
def test_a_run_without_samples_exports_valid_empty_files(migrated_engine, record, tmp_path, fmt):
    bench, _ = record
    run = _store(migrated_engine, bench, None, run_id="run-empty")
    path = _file(migrated_engine, run, fmt, tmp_path)
    if fmt == "csv":
        assert path.read_text() == ",".join(CHANNELS) + "\n"
    elif fmt == "mat":
        mat = scipy.io.loadmat(path)
        assert all(mat[name].size == 0 for name in CHANNELS) and str(mat["run"]["id"][0, 0][0]) == "run-empty"
    else:
        with h5py.File(path, "r") as h5:
            assert all(h5[name].shape == (0,) for name in CHANNELS) and h5.attrs["samples"] == 0


def test_a_read_keeps_to_the_rows_counted_when_it_began(stored):
    engine, run, predicted = stored
    n, chunks = counted_chunks(engine, run.id)
    assert n == len(predicted)
    with Session(engine) as session:  # the recorder stores one more chunk meanwhile
        session.add(TraceChunk(run_id=run.id, first_tick=n, rows=10, data=encode_rows(predicted.samples[:10])))
        session.commit()
    assert sum(len(chunk.rows) for chunk in chunks) == n
    n, chunks = counted_chunks(engine, run.id)
    assert n == len(predicted) + 10
    with Session(engine) as session:  # the run is re-stored meanwhile: a chunk goes
        session.execute(delete(TraceChunk).where(TraceChunk.run_id == run.id, TraceChunk.first_tick == 0))
        session.commit()
    with pytest.raises(ValueError, match="chunks changed while being read"):
        list(chunks)


def test_unknown_format_is_refused(stored):
    engine, run, _ = stored
    with pytest.raises(ValueError, match="unknown export format 'xlsx'"):
        export_stream(engine, run, "xlsx")


@pytest.mark.parametrize("fmt", ["mat", "h5"])
def test_temporary_files_are_gone_when_streamed_or_dropped(stored, tmp_path, monkeypatch, fmt):
    engine, run, _ = stored
    spool = tmp_path / "spool"
    spool.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(spool))
    stream = export_stream(engine, run, fmt)
    assert list(spool.iterdir()) == []  # written, open, and already unlinked
    first = next(stream)
    assert first and list(spool.iterdir()) == []
    stream.close()  # a client that goes away mid-download
    assert b"".join(export_stream(engine, run, fmt))
    assert list(spool.iterdir()) == []


# --- the report ----------------------------------------------------------------------------


def _report(engine, run, max_points: int = 2000) -> str:
    with Session(engine) as session:
        return render_page(f"Run {run.profile_name}", run_sections(session, session.get(Run, run.id), max_points))


def _figures(page: str) -> dict[str, dict]:
    found = re.findall(r'<script type="application/json" data-figure-for="([^"]+)">(.*?)</script>', page, flags=re.S)
    return {name: json.loads(spec) for name, spec in found}


def test_report_is_self_contained(stored):
    engine, run, _ = stored
    page = _report(engine, run)
    sources = re.findall(r"<(?:script|link|img|iframe)\b[^>]*\b(?:src|href)\s*=", page, flags=re.I)
    assert sources == []
    assert page.count("plotly.js v") == 1  # the library, embedded once
    for title in ("Run summary", "Metrics", "Bench and controller", "Force tracking", "Force error", "Valve command and spool",
                  "Test-article motion", "Chamber pressures", "Frequency response", "Load locus", "Events", "Timing"):  # fmt: skip
        assert f">{title}</h2>" in page, title
    assert "dual-ten bandwidth (Hz)" in page and "olga" in page and loadsim.__version__ in page and "<td>0.0.9</td>" in page


def test_report_plots_equal_the_stored_data_decimated_as_the_data_route(stored):
    engine, run, predicted = stored
    figures = _figures(_report(engine, run, max_points=500))
    shown = decimate(np.arange(len(predicted)), predicted.samples, run.period_s, SIGNALS, 500)
    time_s, channels = shown.time_s, shown.channels
    assert 200 <= len(time_s) <= 500  # 20 buckets of the 12 signals: 2 x 12 x 20 = 480 at most
    force = {trace["meta"]: trace for trace in figures[f"{run.id}-force"]["data"]}
    assert force["force_n"]["x"] == time_s.tolist() and force["force_n"]["y"] == channels["force_n"].tolist()
    assert force["force_ref_n"]["y"] == channels["force_ref_n"].tolist()
    (error,) = figures[f"{run.id}-error"]["data"]
    assert error["y"] == (channels["force_ref_n"] - channels["force_n"]).tolist()
    valve = figures[f"{run.id}-valve"]
    assert [t["meta"] for t in valve["data"]] == ["command_v", "spool_v"]
    max_v = load_bench().valve.max_command_v
    assert {s["y0"] for s in valve["layout"]["shapes"] if s["type"] == "line"} == {-max_v, max_v}
    locus = {trace["meta"]: trace for trace in figures[f"{run.id}-locus"]["data"]}
    assert (
        locus["load_locus"]["x"] == actuator_force_n(load_bench(), channels).tolist()
        and locus["load_locus"]["y"] == channels["load_velocity_mm_s"].tolist()
    )
    assert min(locus["retraction_speed_mm_s"]["y"]) < 0 < max(locus["extension_speed_mm_s"]["y"])
    frf = {trace["meta"]: trace for trace in figures[f"{run.id}-frf"]["data"]}
    assert min(frf["gain_db"]["x"]) >= 0.5 and max(frf["gain_db"]["x"]) <= 12


@pytest.mark.parametrize("max_points", [500, 2000])
def test_report_plots_keep_every_signals_extremes_of_every_bucket(migrated_engine, record, max_points):
    """Spikes in different signals at different times: each time plot holds, for every signal it
    shows, exactly each bucket's full-rate minimum and maximum (the signals decimated together)."""
    bench, predicted = record
    samples = predicted.samples.copy()
    for sample, name, value in (
        (700, "command_v", 9.5),
        (2500, "force_n", -8000),
        (4100, "pressure_a_mpa", 30),
        (6600, "test_position_mm", 3),
    ):
        samples[sample, SIGNALS.index(name)] = value
    run = _store(migrated_engine, bench, samples, run_id="run-spikes")
    shown, times = {}, set()
    for key in ("force", "valve", "motion", "pressures"):
        for trace in _figures(_report(migrated_engine, run, max_points))[f"{run.id}-{key}"]["data"]:
            shown[trace["meta"]] = np.asarray(trace["y"])
            times.add(tuple(trace["x"]))
    (time_s,) = times  # one time axis for every plot
    ticks = np.rint(np.asarray(time_s) / run.period_s).astype(np.int64)
    assert set(shown) == {
        "force_ref_n",
        "force_n",
        "command_v",
        "spool_v",
        "test_position_mm",
        "test_velocity_est_mm_s",
        "pressure_a_mpa",
        "pressure_b_mpa",
    }
    full = {name: samples[:, SIGNALS.index(name)].astype(np.float64) for name in shown}
    assert_every_bucket_extreme(np.arange(len(samples)), full, ticks, shown, max_points, channels=len(SIGNALS))
    assert max(shown["command_v"]) == 9.5 and min(shown["force_n"]) == -8000 and max(shown["pressure_a_mpa"]) == 30


def test_report_escapes_text(migrated_engine, record):
    bench, predicted = record
    run = _store(migrated_engine, bench, predicted.samples[:3000], name="<script>alert(1)</script>", run_id="run-hostile")
    page = _report(migrated_engine, run)
    assert "<script>alert(1)</script>" not in page
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "<b>force</b>" not in page  # an event's text, escaped too
    assert "No frequency response" in page  # 3 s: too short for one


def test_report_of_a_run_without_samples(migrated_engine, record):
    bench, _ = record
    page = _report(migrated_engine, _store(migrated_engine, bench, None, run_id="run-none"))
    assert "No samples were stored for this run." in page and _figures(page) == {}


@pytest.fixture
def load_run(migrated_engine):
    """A stored run of the shipped 2 Hz 300 N/mm spring (its prediction and metrics)."""
    bench = load_bench()
    profile = load_profile(REPO / "profiles" / "hil" / "spring-300n-per-mm-2hz.yaml")
    predicted = predict(bench, profile)
    metrics = {**run_metrics(predicted, bench.valve.max_command_v), **virtual_load_metrics(predicted, profile)}
    run = _store(migrated_engine, bench, predicted.samples, profile.name, "run-load", profile.model_dump(mode="json"), metrics)
    return migrated_engine, run, bench, profile


def _expected_load(bench, profile, metrics) -> dict:
    analysis = load_analysis(bench, profile.virtual_load)
    return {
        "model": "spring_damper_mass",
        "parameters": profile.virtual_load.model_dump(mode="json", exclude={"model"}),
        "analysis": json.loads(json.dumps(finite_or_none(analysis.as_dict(bode=False)))),
        "measured": {name: metrics[name] for name in VIRTUAL_LOAD_METRICS if name in metrics},
    }


def test_the_virtual_load_is_in_the_h5_and_mat_metadata(load_run, tmp_path):
    engine, run, bench, profile = load_run
    expected = _expected_load(bench, profile, run.metrics)
    assert expected["parameters"]["stiffness_n_per_mm"] == 300 and expected["analysis"]["margins"]["accepted"] is True
    assert set(expected["measured"]) == {
        "rendered_stiffness_n_per_mm", "rendered_phase_deg", "virtual_load_error_rms_n", "virtual_load_error_on_truth"
    }  # fmt: skip
    assert expected["measured"]["virtual_load_error_on_truth"] is True  # a simulated run: judged on the noise-free channels
    assert expected["measured"]["rendered_stiffness_n_per_mm"] == pytest.approx(300, rel=0.05)
    with h5py.File(_file(engine, run, "h5", tmp_path), "r") as h5:
        assert json.loads(h5.attrs["virtual_load_json"]) == expected
    mat = scipy.io.loadmat(_file(engine, run, "mat", tmp_path), squeeze_me=True, chars_as_strings=True)
    assert json.loads(str(mat["run"]["virtual_load_json"])) == expected


def test_the_compensator_is_in_the_h5_and_mat_metadata(stored, tmp_path):
    engine, run, _ = stored
    assert (run_metadata(engine, run)["compensator"], run_metadata(engine, run)["compensator_json"]) == ("", "null")  # not recorded
    record = {"method": "drive", "settings": None, "drive_id": 7, "drive_iteration": 3, "final": {}, "drive_saturation": {"feasible": True}}
    with Session(engine, expire_on_commit=False) as session:
        session.get(Run, run.id).compensator = record
        session.commit()
        run = session.get(Run, run.id)
    with h5py.File(_file(engine, run, "h5", tmp_path), "r") as h5:
        assert (h5.attrs["compensator"], h5.attrs["compensator_drive_id"]) == ("drive", 7)
        assert json.loads(h5.attrs["compensator_json"]) == record
    mat = scipy.io.loadmat(_file(engine, run, "mat", tmp_path), squeeze_me=True, chars_as_strings=True)
    assert (str(mat["run"]["compensator"]), int(mat["run"]["compensator_drive_id"])) == ("drive", 7)
    assert json.loads(str(mat["run"]["compensator_json"])) == record


def test_a_run_without_a_load_has_none_in_metadata_and_report(stored):
    engine, run, _ = stored
    assert run_metadata(engine, run)["virtual_load_json"] == "null"
    with Session(engine) as session:
        assert "Virtual load" not in {fragment.title for fragment in run_sections(session, session.get(Run, run.id))}


def test_the_report_has_the_virtual_load_section(load_run):
    engine, run, bench, profile = load_run
    with Session(engine) as session:
        sections = {fragment.title: fragment.html for fragment in run_sections(session, session.get(Run, run.id))}
    html = sections["Virtual load"]
    analysis = load_analysis(bench, profile.virtual_load)
    assert "Model: spring_damper_mass" in html and "stiffness_n_per_mm" in html and "max_force_n" in html
    for figure_value in (analysis.margins.gain_margin_db, analysis.band.gain_hz, analysis.band.phase_hz, run.metrics["rendered_phase_deg"]):
        assert f"{figure_value:.6g}" in html, figure_value
    assert "accepted" in html and "rendered_stiffness_n_per_mm" in html and "N/mm" in html

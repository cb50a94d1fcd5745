"""A console whose bench runs at 4 kHz (controller.period_s 0.25 ms), against a real
`loadsim serve`: the run paced live, its row, stored samples, data, exports and report all
at the run's own period, and its record the 4 kHz prediction's."""

from __future__ import annotations

import io

import h5py
import numpy as np
import pytest
import yaml

from loadsim.analysis.predict import predict
from loadsim.physics.bench import load_bench
from loadsim.profiles import Profile, sample_count
from tests.api.live import LiveServer, short_profile, wait_run_final
from tests.conftest import BENCHES

PERIOD_S = 0.00025


@pytest.fixture(scope="module")
def four_khz(tmp_path_factory):
    """A server of its own on a 4 kHz bench; what a 2 s run through it left behind."""
    folder = tmp_path_factory.mktemp("four-khz")
    config = yaml.safe_load((BENCHES / "metu-2014.yaml").read_text())
    config["controller"]["period_s"] = PERIOD_S
    bench_path = folder / "bench-4khz.yaml"
    bench_path.write_text(yaml.safe_dump(config))
    server = LiveServer(folder / "data", f"sqlite:///{folder / 'loadsim.db'}", env={"LOADSIM_BENCH": str(bench_path)})
    server.start()
    seen: dict = {"bench": load_bench(bench_path), "profile": short_profile(2.0, name="4 kHz run")}
    try:
        with server.client(server.admin_token()) as admin:
            seen["bench_state"] = admin.get("/bench").json()
            step = {"name": "sweep", "profile": seen["profile"], "criteria": [{"metric": "gain_db_at_hz[900]", "lower": -3}]}
            seen["plan_900_hz"] = admin.post("/plans", json={"name": "900 Hz at 4 kHz", "steps": [step]})
            assert admin.post("/bench/lease").status_code == 200
            started = admin.post("/runs", json={"profile": seen["profile"]})
            assert started.status_code == 201, started.text
            run_id = started.json()["id"]
            seen["run"] = wait_run_final(admin, run_id)
            seen["csv"] = np.loadtxt(io.StringIO(admin.get(f"/runs/{run_id}/data.csv").text), delimiter=",", skiprows=1, ndmin=2)
            seen["h5"] = admin.get(f"/runs/{run_id}/export", params={"format": "h5"}).content
            seen["data"] = admin.get(f"/runs/{run_id}/data", params={"channels": "force_n", "max_points": 200_000}).json()
            seen["report"] = admin.get(f"/runs/{run_id}/report").text
    finally:
        server.stop()
    return seen


def test_the_bench_runs_at_4_khz_and_the_run_records_its_period(four_khz):
    assert four_khz["bench_state"]["configuration"]["controller"]["period_s"] == PERIOD_S
    run = four_khz["run"]
    assert run["state"] == "done", run["trip_cause"]
    assert run["period_s"] == PERIOD_S
    profile_samples = sample_count(Profile.model_validate(four_khz["profile"]), PERIOD_S)
    assert profile_samples == 8001 and run["samples"] > profile_samples  # the unload is recorded too
    assert run["duration_s"] == pytest.approx(run["samples"] * PERIOD_S)
    assert isinstance(run["timing"]["late_ticks"], int) and run["timing"]["ticks"] >= run["samples"] - 1
    assert run["metrics"]["rms_error_n"] > 0


def test_its_stored_record_is_the_4_khz_prediction(four_khz):
    expected = predict(four_khz["bench"], Profile.model_validate(four_khz["profile"]))
    stored = four_khz["csv"]
    assert len(stored) == four_khz["run"]["samples"]
    # CSV carries float32 samples with 7 significant digits
    np.testing.assert_allclose(stored[: len(expected), 1:], expected.samples, rtol=1e-6, atol=1e-4)


def test_exports_data_and_report_use_the_run_period(four_khz):
    n = four_khz["run"]["samples"]
    csv_time_s = four_khz["csv"][:, 0]
    np.testing.assert_allclose(csv_time_s, np.arange(n) * PERIOD_S, atol=1e-6)
    with h5py.File(io.BytesIO(four_khz["h5"]), "r") as h5:
        np.testing.assert_allclose(h5["time_s"][:], np.arange(n) * PERIOD_S, rtol=1e-12)
        assert h5.attrs["period_s"] == PERIOD_S
    data = four_khz["data"]
    assert data["samples"] == n and not data["decimated"]
    np.testing.assert_allclose(data["time_s"], np.arange(n) * PERIOD_S, rtol=1e-12)
    assert len(data["channels"]["force_n"]) == n
    assert "0.00025" in four_khz["report"]


def test_a_response_below_its_nyquist_frequency_is_a_criterion_at_4_khz(four_khz):
    """900 Hz is above a 1 kHz record's Nyquist frequency (refused there: test_plans), below a 4 kHz one's."""
    created = four_khz["plan_900_hz"]
    assert created.status_code == 201, created.text
    assert created.json()["body"]["steps"][0]["criteria"][0]["metric"] == "gain_db_at_hz[900]"

"""Exports and the report of a run made on the real server: every format equals the stored samples.

A viewer downloads what an operator recorded (a 3 s inline profile): data.csv, the csv, mat and
h5 exports and the HTML report; bad requests get 422 naming ``format``, 404 and 401.
"""

from __future__ import annotations

import io

import h5py
import numpy as np
import pytest
import scipy.io

import loadsim
from loadsim.channels import CHANNELS, SIGNALS, UNITS
from tests.api.live import new_user, settle, short_profile, wait_bench_state, wait_run_final


@pytest.fixture(scope="module")
def module_user(server):
    """``module_user(role, prefix)``: users that live as long as the module (the conftest's ``make_user`` is per test)."""
    admin = server.client(server.admin_token)
    made = []

    def make(role: str, prefix: str):
        username, password, token = new_user(server.server, admin, role, prefix)
        made.append(server.client(token))
        return username, password, made[-1]

    yield make
    for http in made:
        http.close()
    admin.close()


@pytest.fixture(scope="module")
def recorded(server, module_user):
    """A finished 3 s run, its full-rate data from GET /runs/{id}/data, and a viewer's client."""
    admin = server.client(server.admin_token)
    settle(admin)
    _, _, operator = module_user("operator", prefix=f"export_op_{server.backend}")
    try:
        assert operator.post("/bench/lease").status_code == 200
        started = operator.post("/runs", json={"profile": short_profile(3.0, name="api export 3 s")})
        assert started.status_code == 201, started.text
        run = wait_run_final(operator, started.json()["id"], timeout_s=60)
        wait_bench_state(operator, "idle", 30)
    finally:
        operator.delete("/bench/lease")
        admin.close()
    _, _, viewer = module_user("viewer", prefix=f"export_viewer_{server.backend}")
    data = viewer.get(f"/runs/{run['id']}/data", params={"max_points": 200_000}).json()
    assert not data["decimated"] and data["samples"] == run["samples"] > 3000
    return run, data, viewer


def _download(viewer, run_id: str, fmt: str, tmp_path):
    response = viewer.get(f"/runs/{run_id}/export", params={"format": fmt})
    assert response.status_code == 200, response.text[:300]
    assert response.headers["content-disposition"] == f'attachment; filename="run-{run_id}.{fmt}"'
    path = tmp_path / f"run.{fmt}"
    path.write_bytes(response.content)
    return response, path


def test_csv_export_is_data_csv_and_every_sample(recorded, tmp_path):
    run, data, viewer = recorded
    response, _ = _download(viewer, run["id"], "csv", tmp_path)
    assert response.headers["content-type"].startswith("text/csv")
    assert response.content == viewer.get(f"/runs/{run['id']}/data.csv").content
    header, _, body = response.text.partition("\n")
    assert header.split(",") == list(CHANNELS)
    table = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2)
    assert table.shape == (run["samples"], len(CHANNELS))
    np.testing.assert_allclose(table[:, 0], data["time_s"], atol=1e-6)
    for index, name in enumerate(SIGNALS):
        np.testing.assert_allclose(table[:, index + 1], data["channels"][name], rtol=1e-6, atol=1e-9)  # 7 significant digits


def test_mat_export_equals_the_stored_samples(recorded, tmp_path):
    run, data, viewer = recorded
    _, path = _download(viewer, run["id"], "mat", tmp_path)
    mat = scipy.io.loadmat(path, squeeze_me=True)
    np.testing.assert_array_equal(mat["time_s"], data["time_s"])
    for name in SIGNALS:
        np.testing.assert_array_equal(mat[name], data["channels"][name])  # float32 -> float64 both ways: exact
    assert {name: str(mat["units"][name]) for name in CHANNELS} == UNITS
    assert str(mat["run"]["id"]) == run["id"] and str(mat["run"]["state"]) == run["state"] == "done"
    assert str(mat["run"]["profile_name"]) == "api export 3 s"


def test_h5_export_equals_the_stored_samples(recorded, tmp_path):
    run, data, viewer = recorded
    _, path = _download(viewer, run["id"], "h5", tmp_path)
    with h5py.File(path, "r") as h5:
        np.testing.assert_array_equal(h5["time_s"][:], data["time_s"])
        for name in SIGNALS:
            np.testing.assert_array_equal(h5[name][:].astype(np.float64), data["channels"][name])
            assert h5[name].attrs["units"] == UNITS[name]
        assert h5.attrs["id"] == run["id"] and h5.attrs["samples"] == run["samples"]
        assert h5.attrs["software_version"] == run["software_version"] == loadsim.__version__  # the version that ran it


def test_the_report_is_html_of_the_run(recorded):
    run, _, viewer = recorded
    response = viewer.get(f"/runs/{run['id']}/report")
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/html")
    assert "api export 3 s" in response.text and f"{run['id']}-force" in response.text


def test_bad_export_requests(recorded, server):
    run, _, viewer = recorded
    for params in ({"format": "xlsx"}, {}):
        response = viewer.get(f"/runs/{run['id']}/export", params=params)
        assert response.status_code == 422, response.text
        assert [e["loc"] for e in response.json()["detail"]] == [["query", "format"]]
    assert viewer.get(f"/runs/{'0' * 32}/export", params={"format": "csv"}).status_code == 404
    assert viewer.get(f"/runs/{'0' * 32}/report").status_code == 404
    assert viewer.get(f"/runs/{run['id']}/report", params={"max_points": 5}).status_code == 422
    with server.client() as anonymous:
        assert anonymous.get(f"/runs/{run['id']}/export", params={"format": "csv"}).status_code == 401
        assert anonymous.get(f"/runs/{run['id']}/report").status_code == 401

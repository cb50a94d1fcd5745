"""Virtual loads that are not compiled, on a real server: an FMU refused naming the field, a run
to done whose record, report and export name the FMU and its hash, an FMU that returns NaN
ending its run in an unload; a streamed load run to done with its statistics, one whose
stream stops unloading as stale, and the shipped stream profile fed by `loadsim stream-send`."""

from __future__ import annotations

import hashlib
import math
import socket
import subprocess
import sys
import time

import h5py
import numpy as np
import yaml

from loadsim.runtime.stream_sender import StreamSender
from tests.api.live import wait_bench_state, wait_run_final
from tests.conftest import REPO
from tests.virtual_loads import fmu_profile, free_udp_port, stream_profile


def test_a_bad_fmu_is_refused_naming_the_field_at_check_and_run_start(idle_bench, make_user, spring_fmu, tmp_path):
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    missing = fmu_profile(tmp_path / "absent.fmu")
    integer_input = fmu_profile(spring_fmu)
    integer_input["virtual_load"]["inputs"]["position_mm"] = "steps"
    for body, loc, reason in (
        (missing, ["body", "profile", "virtual_load", "path"], "no FMU file"),
        (integer_input, ["body", "profile", "virtual_load", "inputs", "position_mm"], "is Integer, not a real"),
    ):
        for path in ("/profiles/check", "/runs"):
            refused = http.post(path, json={"profile": body})
            assert refused.status_code == 422, (path, refused.text)
            (error,) = refused.json()["detail"]
            assert error["loc"] == loc and reason in error["msg"], (path, error)
    assert http.get("/runs", params={"profile_name": "FMU spring"}).json() == []  # nothing half-started


def test_an_fmu_run_runs_to_done_and_its_record_names_the_fmu(idle_bench, make_user, spring_fmu, tmp_path):
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    body = fmu_profile(spring_fmu, duration_s=3.0)
    sha256 = hashlib.sha256(spring_fmu.read_bytes()).hexdigest()
    check = http.post("/profiles/check", json={"profile": body})
    assert check.status_code == 200, check.text
    external = check.json()["virtual_load"]["external"]
    assert external["fmu"] == "spring_damper" and external["sha256"] == sha256 and external["step_cost_p99_s"] < 0.3e-3
    assert check.json()["feasible"] and max(map(abs, check.json()["locus"]["force_n"])) > 1000  # the FMU's force on the planned motion
    started = http.post("/runs", json={"profile": body})
    assert started.status_code == 201, started.text
    run = wait_run_final(http, started.json()["id"], 90)
    assert run["state"] == "done", run["trip_cause"]
    assert run["profile"]["virtual_load"]["sha256"] == sha256  # pinned: the record names the very file
    metrics = run["metrics"]
    assert abs(metrics["rendered_stiffness_n_per_mm"] - 300) < 20
    data = http.get(f"/runs/{run['id']}/data", params={"channels": "virtual_load_n,test_position_mm", "max_points": 20000}).json()
    load_n = np.asarray(data["channels"]["virtual_load_n"])
    assert 800 < np.abs(load_n).max() < 1600  # about 300 N/mm times the article's 4 to 5 mm
    report = http.get(f"/runs/{run['id']}/report")
    assert report.status_code == 200 and sha256 in report.text and "spring-damper.fmu" in report.text
    export = http.get(f"/runs/{run['id']}/export", params={"format": "h5"})
    assert export.status_code == 200, export.text[:300]
    (tmp_path / "run.h5").write_bytes(export.content)
    with h5py.File(tmp_path / "run.h5", "r") as h5:
        assert h5.attrs["virtual_load_model"] == "fmu"
        assert h5.attrs["virtual_load_fmu"] == "spring-damper.fmu" and h5.attrs["virtual_load_fmu_sha256"] == sha256


def test_an_fmu_returning_nan_unloads_the_run_with_its_cause(idle_bench, make_user, spring_fmu):
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    body = fmu_profile(spring_fmu, duration_s=3.0, nan_after_s=1.0)
    check = http.post("/profiles/check", json={"profile": body}).json()
    assert "returned nan" in check["virtual_load"]["external"]["planned_fault"]  # told beforehand; the run trips if it happens
    started = http.post("/runs", json={"profile": body})
    assert started.status_code == 201, started.text
    run = wait_run_final(http, started.json()["id"], 90)
    assert run["state"] == "tripped"
    cause = run["trip_cause"]
    assert cause["cause"] == "virtual_load" and cause["action"] == "unload" and "returned nan" in cause["message"]
    assert 1.0 <= cause["values"]["time_s"] < 1.01
    data = http.get(f"/runs/{run['id']}/data", params={"channels": "force_ref_n,virtual_load_n", "max_points": 20000}).json()
    reference = np.asarray(data["channels"]["force_ref_n"])
    assert np.isfinite(reference).all() and abs(reference[-1]) < 1  # unloaded to zero
    assert not http.get("/bench").json()["valve_enabled"]
    assert http.post("/bench/reset").status_code == 200
    wait_bench_state(http, "idle")


def test_a_streamed_load_runs_to_done_with_its_statistics(idle_bench, make_user):
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    port = free_udp_port()
    sender = StreamSender(port, lambda t: 400 * math.sin(2 * math.pi * 2 * t), duration_s=60.0, repeat_every=101)
    sender.start()
    try:
        time.sleep(0.05)
        started = http.post("/runs", json={"profile": stream_profile(port, duration_s=3.0)})
        assert started.status_code == 201, started.text
        run = wait_run_final(http, started.json()["id"], 90)
    finally:
        sender.stop()
    assert run["state"] == "done", run["trip_cause"]
    stats = run["timing"]["virtual_load"]
    assert stats["model"] == "stream" and stats["frames"] > 2000 and stats["dropped"] > 10 and stats["max_gap_s"] < 0.2
    data = http.get(f"/runs/{run['id']}/data", params={"channels": "virtual_load_n,virtual_load_input", "max_points": 20000}).json()
    assert 300 < np.abs(data["channels"]["virtual_load_n"]).max() <= 400
    report = http.get(f"/runs/{run['id']}/report")
    assert report.status_code == 200 and "stream (frames, dropped, malformed, lost, late)" in report.text


def test_a_stream_that_stops_unloads_its_run_as_stale(idle_bench, make_user):
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    port = free_udp_port()
    sender = StreamSender(port, lambda t: 300.0, duration_s=2.0)
    sender.start()
    try:
        time.sleep(0.05)
        started = http.post("/runs", json={"profile": stream_profile(port, duration_s=4.0, stale_after_s=0.1)})
        assert started.status_code == 201, started.text
        run = wait_run_final(http, started.json()["id"], 90)
    finally:
        sender.stop()
    assert run["state"] == "tripped"
    cause = run["trip_cause"]
    assert cause["cause"] == "virtual_load" and "is stale" in cause["message"]
    assert not http.get("/bench").json()["valve_enabled"]


def test_the_shipped_stream_profile_runs_to_done_fed_by_loadsim_stream_send(idle_bench, make_user):
    """profiles/hil/stream-hinge-table-dynamic-pressure.yaml (on a free port, staleness at 1 s) fed by the CLI
    sender as its description says: the streamed dynamic pressure schedules the table, the run
    ends done, and the sender stops by itself with its one-line summary."""
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    body = yaml.safe_load((REPO / "profiles" / "hil" / "stream-hinge-table-dynamic-pressure.yaml").read_text())
    port = body["virtual_load"]["port"] = free_udp_port()
    body["virtual_load"]["stale_after_s"] = 1.0  # the shipped 0.2 s, on a machine that stalls a process for longer
    command = [sys.executable, "-m", "loadsim.cli.main", "stream-send", "--port", str(port), "--condition", "6.5 - 3.5*cos(pi*t/6)"]
    sender = None
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:  # the port is the run's once the sender sends
            probe.bind(("127.0.0.1", port))
            probe.settimeout(30)
            sender = subprocess.Popen([*command, "--duration-s", "40"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            probe.recv(64)
        started = http.post("/runs", json={"profile": body})
        assert started.status_code == 201, started.text
        run = wait_run_final(http, started.json()["id"], 90)
        out, err = sender.communicate(timeout=60)
    finally:
        if sender is not None:
            sender.kill()
    assert run["state"] == "done", run["trip_cause"]
    assert sender.returncode == 0 and err == "", err
    assert (
        out.startswith("stream-send: done, 40000 frames (--condition 6.5 - 3.5*cos(pi*t/6)) to 127.0.0.1:") and len(out.splitlines()) == 1
    )
    stats = run["timing"]["virtual_load"]
    assert stats["model"] == "stream" and stats["frames"] > 10_000
    data = http.get(f"/runs/{run['id']}/data", params={"channels": "virtual_load_input", "max_points": 20000}).json()
    condition = np.asarray(data["channels"]["virtual_load_input"], dtype=float)
    received = condition[condition != 0]  # the unload after the profile has no load input
    assert received.size > 0.9 * 12_000  # every tick of the 12 s profile had the stream's value
    assert 3 <= received.min() < 5 and 9 < received.max() <= 10  # the manoeuvre's dynamic pressure arrived

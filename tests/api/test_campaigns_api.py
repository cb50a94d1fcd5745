"""Campaigns on a real server: started as background jobs on a local Dask cluster kept between
them (closed once idle and at the server's stop), followed, stored sample by sample, paged,
exported as CSV, cancelled keeping what finished; refused while the bench is armed, held to one
process if the bench arms during one; 422 naming the field."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from websockets.sync.client import connect

from loadsim.campaigns import sample_parameters
from loadsim.campaigns.sampling import sample_seed
from loadsim.campaigns.spec import CampaignSpec, resolve_campaign
from loadsim.physics.bench import load_bench
from tests.api.conftest import Deployment, deployment
from tests.api.live import audit_entries, bearer, settle, wait_bench_state, wait_until
from tests.campaign_specs import PROFILE, assert_parquet_matches_csv, small_sizing
from tests.dask_loopback import start_dask, start_scheduler, stop_dask
from tests.db import BACKENDS

#: The local cluster's processes on the module's server (two, whatever the machine's core count).
PROCESSES = 2
#: The module's server closes its cluster this long after the last campaign.
IDLE_S = 8.0
SPEC = {
    "name": "api campaign",
    "parameters": {
        "supply.pressure_mpa": {"distribution": "uniform", "tolerance": "±5 %"},
        "valve.rated_flow_l_min": {"distribution": "normal", "std": "5 %", "lower": 21, "upper": 29},
        # a rod up to 64 mm in a 60 mm bore: some samples make no bench
        "cylinder.rod_diameter_mm": {"distribution": "uniform", "low": 20, "high": 64},
    },
    "seed": 11,
    "samples": 10,
    "profiles": [PROFILE],
    "criteria": [{"metric": "saturated_fraction", "upper": 0.0}, {"metric": "rms_error_n", "upper": 160}],
}
ENDED = ("done", "cancelled", "failed", "interrupted")


@pytest.fixture(scope="module", params=BACKENDS)
def server(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Deployment]:
    """A server of this module's own whose campaigns run on a local cluster of two processes."""
    with deployment(
        request.param,
        tmp_path_factory.mktemp(f"campaigns-{request.param}"),
        "campaigns",
        env={"LOADSIM_CAMPAIGN_WORKERS": str(PROCESSES), "LOADSIM_CAMPAIGN_CLUSTER_IDLE_S": str(IDLE_S)},
    ) as deployed:
        yield deployed


def spec(**changes) -> dict:
    return {**SPEC, **changes}


def wait_campaign(http: httpx.Client, campaign_id: int, predicate, timeout_s: float = 180.0, what: str = "") -> dict:
    return wait_until(
        lambda: (body := http.get(f"/campaigns/{campaign_id}").json()) and predicate(body) and body,
        timeout_s,
        interval_s=0.2,
        what=what or f"campaign {campaign_id}",
    )


def cluster_processes(server: Deployment) -> int:
    """How many local Dask worker processes the server has."""
    return len(cluster_pids(server))


def cluster_pids(server: Deployment) -> list[int]:
    """The server's local Dask worker processes (its children started by multiprocessing's spawn)."""
    parent = str(server.server.process.pid).encode()
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_bytes()
            argv = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        fields = stat.rsplit(b")", 1)[1].split()
        # a worker's parent is the server: its nanny runs there
        if b"spawn_main" in argv and fields[0] not in (b"Z", b"X") and fields[1] == parent:
            pids.append(int(entry.name))
    return pids


def alive(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_bytes().rsplit(b")", 1)[1].split()[0] not in (b"Z", b"X")
    except OSError:
        return False


def test_a_campaign_runs_to_its_summary_and_rows_that_viewers_read_and_export(idle_bench, make_user, server):
    _, _, http = make_user("operator")
    started = http.post("/campaigns", json=SPEC)
    assert started.status_code == 202, started.text
    body = started.json()
    assert body["state"] in ("queued", "running") and (body["samples_total"], body["kind"], body["spec"]["seed"]) == (10, "monte_carlo", 11)
    campaign_id = body["id"]
    job = http.get(f"/jobs/{body['job_id']}").json()
    assert job["kind"] == "campaign" and job["heavy"] is True

    done = wait_campaign(http, campaign_id, lambda c: c["state"] in ENDED, what="the campaign to end")
    assert done["state"] == "done", done
    assert (done["samples_done"], done["progress"]) == (10, 1.0)
    summary = done["summary"]
    assert summary["samples"] == 10 and summary["stopped"] == "done" and summary["workers"] == PROCESSES
    assert 0 < summary["valid"] < 10  # the rods of some samples do not fit their bore
    assert set(summary["metrics"]) >= {f"{PROFILE}:rms_error_n", f"{PROFILE}:feasibility_margin"}
    assert set(summary["sensitivity"][f"{PROFILE}:rms_error_n"]) == set(SPEC["parameters"])
    assert summary["profiles"][PROFILE]["passed"] == summary["passed"]
    assert http.get("/jobs").json()[0]["result"]["campaign_id"] == campaign_id

    # The rows: the draws the campaign's seed gives each index, verdicts that add up to the summary.
    campaign = resolve_campaign(CampaignSpec.model_validate(SPEC), load_bench())
    _, _, viewer = make_user("viewer")
    page = viewer.get(f"/campaigns/{campaign_id}/samples", params={"offset": 0, "limit": 4}).json()
    assert page["total"] == 10 and [s["index"] for s in page["samples"]] == [0, 1, 2, 3]
    tail = viewer.get(f"/campaigns/{campaign_id}/samples", params={"offset": 8, "limit": 4}).json()["samples"]
    assert [s["index"] for s in tail] == [8, 9]
    rows = viewer.get(f"/campaigns/{campaign_id}/samples", params={"limit": 1000}).json()["samples"]
    for row in rows:
        assert row["parameters"] == pytest.approx(sample_parameters(campaign, row["index"]), rel=1e-12)
        assert row["seed"] == sample_seed(11, row["index"])
    verdicts = [row["verdict"] for row in rows]
    assert verdicts.count("pass") == summary["passed"] and verdicts.count("invalid") == 10 - summary["valid"]
    invalid = next(row for row in rows if row["verdict"] == "invalid")
    assert "rod" in invalid["reason"] and invalid["metrics"] == {}

    exported = viewer.get(f"/campaigns/{campaign_id}/samples.csv")
    assert exported.status_code == 200 and exported.headers["content-type"].startswith("text/csv")
    assert f'filename="campaign-{campaign_id}-samples.csv"' in exported.headers["content-disposition"]
    table = list(csv.reader(io.StringIO(exported.text)))
    graded = next(row for row in rows if row["verdict"] in ("pass", "fail"))
    assert table[0] == ["index", "seed", "verdict", "reason", *SPEC["parameters"], *graded["metrics"], f"passed:{PROFILE}"]
    assert len(table) == 11 and [int(line[0]) for line in table[1:]] == list(range(10))
    for line, row in zip(table[1:], rows, strict=True):
        assert line[2] == row["verdict"] and float(line[4]) == row["parameters"]["supply.pressure_mpa"]
        rms = row["metrics"].get(f"{PROFILE}:rms_error_n")
        assert line[table[0].index(f"{PROFILE}:rms_error_n")] == ("" if rms is None else repr(rms))
    parquet = viewer.get(f"/campaigns/{campaign_id}/samples.parquet")
    assert parquet.status_code == 200 and parquet.headers["content-type"] == "application/vnd.apache.parquet"
    assert f'filename="campaign-{campaign_id}-samples.parquet"' in parquet.headers["content-disposition"]
    assert assert_parquet_matches_csv(parquet.content, exported.text) == 10

    # Viewers read; only operators start and cancel.
    assert viewer.get(f"/campaigns/{campaign_id}").json()["summary"] == summary
    assert viewer.get("/campaigns").json()[0]["id"] == campaign_id
    assert viewer.post("/campaigns", json=SPEC).status_code == 403
    assert viewer.post(f"/campaigns/{campaign_id}/cancel").status_code == 403
    refused = http.post(f"/campaigns/{campaign_id}/cancel")
    assert refused.status_code == 409 and "is done" in refused.json()["detail"]
    assert http.get("/campaigns/999999").status_code == 404
    assert http.get("/campaigns/999999/samples").status_code == 404
    assert http.get("/campaigns/999999/samples.parquet").status_code == 404
    assert server.client().get("/campaigns").status_code == 401


SIZING = small_sizing("api sizing")


def test_a_sizing_study_stores_its_designs_with_their_cost(idle_bench, make_user, server):
    _, _, http = make_user("operator")
    started = http.post("/campaigns", json=SIZING)
    assert started.status_code == 202, started.text
    assert (started.json()["kind"], started.json()["samples_total"]) == ("sizing", 4)
    done = wait_campaign(http, started.json()["id"], lambda c: c["state"] in ENDED, what="the sizing study to end")
    assert done["state"] == "done", done
    designs = done["summary"]["designs"]
    campaign = resolve_campaign(CampaignSpec.model_validate(SIZING), load_bench())
    assert sorted(row["design"] for row in designs) == sorted(campaign.design(i).label for i in range(4))
    assert done["summary"]["pareto"] and done["summary"]["pareto"][0] == designs[0]["index"]
    rows = http.get(f"/campaigns/{done['id']}/samples").json()["samples"]
    for row in rows:
        design = campaign.design(row["index"])
        assert row["seed"] is None and row["design"] == design.label and row["cost"] == pytest.approx(design.cost)
        assert row["parameters"] == design.values
    table = list(csv.reader(io.StringIO(http.get(f"/campaigns/{done['id']}/samples.csv").text)))
    assert table[0][:5] == ["index", "design", "cost", "verdict", "reason"] and table[0][5:7] == [
        "valve.rated_flow_l_min",
        "valve.rated_drop_mpa",
    ]
    assert [line[1] for line in table[1:]] == [row["design"] for row in rows]
    exported = http.get(f"/campaigns/{done['id']}/samples.csv").text
    assert assert_parquet_matches_csv(http.get(f"/campaigns/{done['id']}/samples.parquet").content, exported) == 4
    refused = http.post("/campaigns", json={**SIZING, "sizing": {**SIZING["sizing"], "valves": "valves.yaml"}})
    assert refused.status_code == 422 and "give the catalogue inline" in refused.text, refused.text


def test_cancel_keeps_the_finished_samples_and_their_summary(idle_bench, make_user, server):
    username, _, http = make_user("operator")
    started = http.post("/campaigns", json=spec(name="api campaign, cancelled", samples=600))
    assert started.status_code == 202, started.text
    campaign_id, job_id = started.json()["id"], started.json()["job_id"]
    wait_campaign(http, campaign_id, lambda c: c["samples_done"] > 0 or c["state"] in ENDED, what="its first batch")
    with connect(server.server.ws_url, additional_headers=bearer(server.admin_token), open_timeout=10) as ws:  # progress over the stream
        streamed = wait_until(
            lambda: next((j for j in json.loads(ws.recv(timeout=5))["jobs"] if j["id"] == job_id and j["progress"] > 0), None),
            10,
            what="the campaign's progress in a frame",
        )
    assert streamed["kind"] == "campaign" and streamed["message"].endswith("/600 samples"), streamed
    cancelled = http.post(f"/campaigns/{campaign_id}/cancel")
    assert cancelled.status_code == 200, cancelled.text
    ended = wait_campaign(http, campaign_id, lambda c: c["state"] in ENDED, what="the campaign to stop")
    assert ended["state"] == "cancelled", ended
    kept = ended["samples_done"]
    assert 0 < kept < 600
    assert ended["summary"]["stopped"] == "cancelled" and ended["summary"]["samples"] == kept
    page = http.get(f"/campaigns/{campaign_id}/samples", params={"limit": 1000}).json()
    assert page["total"] == kept == len(page["samples"])
    assert http.get(f"/jobs/{ended['job_id']}").json()["state"] == "cancelled"
    for action in ("campaign_started", "campaign_cancelled"):
        (entry,) = audit_entries(server.server, action, str(campaign_id))
        assert entry.username == username and entry.details["job_id"] == job_id, action


@pytest.mark.parametrize(
    ("changes", "loc", "words"),
    [
        ({"parameters": {"valve.no_such_key": {"distribution": "uniform", "tolerance": "5 %"}}}, ["body", "parameters", "valve.no_such_key"], "not a bench value"),
        ({"profiles": ["thesis/no-such-profile"]}, ["body", "profiles", 0], "no library profile"),
        ({"profiles": [PROFILE, "mine.yaml"]}, ["body", "profiles", 1], "library key"),
        ({"bench": "other.yaml"}, ["body", "bench"], "the console's bench"),
        ({"samples": 0}, ["body", "samples"], "greater than or equal to 1"),
        ({"criteria": [{"metric": "no_such_metric", "upper": 1}]}, ["body", "criteria", 0, "metric"], ""),
        ({"parameters": {"supply.pressure_mpa": {"distribution": "uniform", "low": 13, "high": 12}}}, ["body", "parameters", "supply.pressure_mpa"], "below high"),
    ],
)  # fmt: skip
def test_a_bad_specification_is_a_422_naming_the_field(make_user, server, changes, loc, words):
    _, _, http = make_user("operator")
    before = len(http.get("/campaigns", params={"limit": 500}).json())
    refused = http.post("/campaigns", json=spec(**changes))
    assert refused.status_code == 422, refused.text
    error = refused.json()["detail"][0]
    assert error["loc"][: len(loc)] == loc and words in error["msg"], error
    assert len(http.get("/campaigns", params={"limit": 500}).json()) == before  # nothing stored


def test_refused_while_the_bench_is_armed_and_held_to_one_process_if_it_arms_during_one(idle_bench, make_user, server):
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    try:
        assert http.post("/bench/arm").status_code == 200
        before = len(http.get("/campaigns").json())
        refused = http.post("/campaigns", json=SPEC)
        assert refused.status_code == 409 and "the bench is armed" in refused.json()["detail"], refused.text
        assert len(http.get("/campaigns").json()) == before  # nothing stored
        assert http.post("/bench/disarm").status_code == 200
        wait_bench_state(http, "idle")

        started = http.post("/campaigns", json=spec(name="api campaign, held", samples=500))
        assert started.status_code == 202, started.text
        campaign_id = started.json()["id"]
        wait_campaign(http, campaign_id, lambda c: c["samples_done"] > 0, what="its first batch")
        assert cluster_processes(server) == PROCESSES
        assert http.post("/bench/lease").status_code == 200  # renewed: a loaded machine may take the lease's 30 s to start the cluster
        assert http.post("/bench/arm").status_code == 200
        held = wait_campaign(
            http, campaign_id, lambda c: "held to 1 process while the bench is armed" in c["message"] or c["state"] in ENDED
        )
        assert held["state"] == "running", held
        wait_until(lambda: cluster_processes(server) == 1, 30, what="the local cluster to shrink to one process")
        assert http.post("/bench/disarm").status_code == 200
        wait_until(lambda: cluster_processes(server) == PROCESSES, 60, what="the local cluster to grow back")
        done = wait_campaign(http, campaign_id, lambda c: c["state"] in ENDED, what="the campaign to end")
        assert done["state"] == "done" and done["samples_done"] == 500, done
        indices = [s["index"] for s in http.get(f"/campaigns/{campaign_id}/samples", params={"limit": 1000}).json()["samples"]]
        assert indices == list(range(500))  # the batches of the retired process ran again elsewhere, none twice
    finally:
        settle(http)
        http.delete("/bench/lease")


def test_two_campaigns_reuse_one_cluster_which_closes_once_idle(idle_bench, make_user, server):
    _, _, http = make_user("operator")
    ids = []
    for name in ("api campaign, first", "api campaign, second"):
        started = http.post("/campaigns", json=spec(name=name, samples=4))
        assert started.status_code == 202, started.text
        done = wait_campaign(http, started.json()["id"], lambda c: c["state"] in ENDED, what=f"{name} to end")
        assert done["state"] == "done", done
        ids.append(done["id"])
    first, second = (http.get(f"/campaigns/{i}").json()["summary"] for i in ids)
    assert second["cluster"]["scheduler"] == first["cluster"]["scheduler"] and second["cluster"]["reused"] is True
    assert second["cluster"]["start_s"] == 0 and second["timings_s"]["cluster_start_s"] == 0 and second["timings_s"]["warm_up_s"] == 0
    if not first["cluster"]["reused"]:  # it started the cluster: the start is reported apart from its wall time
        assert first["cluster"]["start_s"] > 0 and first["timings_s"]["cluster_start_s"] == 0
    report = http.get(f"/campaigns/{ids[1]}/report").text
    assert "cluster start (s)" in report and second["cluster"]["scheduler"] in report
    status = http.get("/campaigns/cluster").json()
    assert status["running"] and status["kind"] == "local" and status["scheduler"] == first["cluster"]["scheduler"]
    assert status["processes"] == PROCESSES and status["jobs_served"] >= 2 and status["in_use"] == 0
    assert status["idle_timeout_s"] == IDLE_S and cluster_processes(server) == PROCESSES
    # Idle: it closes, and no worker process is left.
    wait_until(lambda: not http.get("/campaigns/cluster").json()["running"], IDLE_S + 30, what="the idle cluster to close")
    wait_until(lambda: cluster_processes(server) == 0, 30, what="no cluster process left")
    assert http.get("/campaigns/cluster").json()["jobs_served"] == 0
    # The next campaign starts a new one.
    started = http.post("/campaigns", json=spec(name="api campaign, after idle", samples=2))
    done = wait_campaign(http, started.json()["id"], lambda c: c["state"] in ENDED, what="the campaign after idle to end")
    assert done["state"] == "done" and done["summary"]["cluster"]["reused"] is False and done["summary"]["cluster"]["start_s"] > 0


def test_the_server_stop_leaves_no_cluster_process(tmp_path):
    with deployment("sqlite", tmp_path, "cluster stop", env={"LOADSIM_CAMPAIGN_WORKERS": "1"}) as deployed:
        with deployed.client(deployed.admin_token) as http:
            started = http.post("/campaigns", json=spec(name="api campaign, then the server stops", samples=2))
            assert started.status_code == 202, started.text
            done = wait_campaign(http, started.json()["id"], lambda c: c["state"] in ENDED, what="the campaign to end")
            assert done["state"] == "done", done
            assert http.get("/campaigns/cluster").json()["running"]  # kept for the next campaign (idle timeout 300 s)
            pids = cluster_pids(deployed)
            assert len(pids) == 1
    wait_until(lambda: not any(alive(pid) for pid in pids), 30, what="the cluster's worker to end with the server")


def test_on_an_external_cluster_a_campaign_runs_while_the_bench_is_armed(tmp_path):
    """With LOADSIM_DASK_SCHEDULER the samples are computed elsewhere: an armed bench refuses nothing;
    a scheduler that has gone fails the campaign with the reason."""
    from distributed import Client

    address, scheduler = start_scheduler(tmp_path)
    worker = None
    try:
        worker = start_dask("worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard", log=tmp_path / "worker.log")
        with Client(address, timeout=30) as client:
            client.wait_for_workers(1, timeout=120)
        with deployment("sqlite", tmp_path, "external", env={"LOADSIM_DASK_SCHEDULER": address}) as deployed:
            with deployed.client(deployed.admin_token) as http:
                assert http.post("/bench/lease").status_code == 200
                try:
                    assert http.post("/bench/arm").status_code == 200
                    started = http.post("/campaigns", json=spec(name="api campaign, external", samples=6))
                    assert started.status_code == 202, started.text
                    assert http.get(f"/jobs/{started.json()['job_id']}").json()["heavy"] is False
                    done = wait_campaign(http, started.json()["id"], lambda c: c["state"] in ENDED, what="the campaign to end")
                    assert done["state"] == "done" and done["samples_done"] == 6 and done["summary"]["workers"] == 1, done
                    assert http.get("/bench").json()["state"] == "armed"
                    assert cluster_processes(deployed) == 0  # no local cluster was started
                    for process in (worker, scheduler):
                        stop_dask(process)
                    lost = http.post("/campaigns", json=spec(name="api campaign, no scheduler", samples=6))
                    assert lost.status_code == 202, lost.text
                    failed = wait_campaign(http, lost.json()["id"], lambda c: c["state"] in ENDED, what="the campaign to fail")
                    assert failed["state"] == "failed" and failed["error"].startswith(f"cannot reach the Dask scheduler at {address}"), (
                        failed
                    )
                    assert failed["samples_done"] == 0 and failed["summary"] is None
                    assert http.get(f"/jobs/{failed['job_id']}").json()["state"] == "failed"
                finally:
                    settle(http)
                    http.delete("/bench/lease")
    finally:
        for process in (worker, scheduler):
            if process is not None:
                stop_dask(process)

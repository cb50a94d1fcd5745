"""A drive learnt on one bench configuration version is refused on another: a server of its own
learns a drive, a new configuration version is posted, and after the restart that puts it in
force a run naming the drive is 422 at drive_id (SQLite only: the rule is the server's, not the
database's)."""

from __future__ import annotations

from tests.api.live import LiveServer, login
from tests.api.test_drives import chirp, stored_profile, wait_drive


def test_a_drive_from_another_bench_configuration_version_is_refused(tmp_path):
    url = f"sqlite:///{tmp_path / 'loadsim.db'}"
    first = LiveServer(tmp_path / "data", url, log_path=tmp_path / "first-server.log")
    second = None
    try:
        first.start()
        with first.client(first.admin_token()) as admin:
            profile_id = stored_profile(admin, chirp("bench version chirp", duration_s=2.0))
            started = admin.post("/drives", json={"profile_id": profile_id, "iterations": 1, "model_only": True})
            assert started.status_code == 202, started.text
            drive = wait_drive(admin, started.json()["id"], lambda d: d["state"] not in ("queued", "running"))
            assert drive["state"] == "done", drive
            config = admin.get("/bench").json()["configuration"]
            config["controller"]["kp_v_per_n"] = 0.005
            posted = admin.post("/bench/config", json={"config": config, "comment": "softer gain, for the next start"})
            assert posted.status_code == 201, posted.text
        first.stop()
        second = LiveServer(tmp_path / "data", url, admin_password=first.admin_password, log_path=tmp_path / "second-server.log")
        second.start()
        with second.client(login(second.base_url, "admin", first.admin_password)) as admin:
            assert admin.get("/bench").json()["config_version_id"] == posted.json()["id"] != drive["bench_config_version_id"]
            assert admin.post("/bench/lease").status_code == 200
            refused = admin.post("/runs", json={"profile_id": profile_id, "drive_id": drive["id"]})
            assert refused.status_code == 422, refused.text
            (detail,) = refused.json()["detail"]
            assert detail["loc"] == ["body", "drive_id"] and "bench configuration version" in detail["msg"], detail
            assert admin.post("/runs", json={"profile_id": profile_id}).status_code == 201  # the profile alone still runs
    finally:
        first.stop()
        if second is not None:
            second.stop()

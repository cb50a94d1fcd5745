"""The catalog endpoints serve the channel and metric registries, with units, to signed-in users."""

from __future__ import annotations

import httpx

from loadsim.analysis.metric_registry import METRICS
from loadsim.channels import REGISTRY


def test_metrics_are_the_registry_with_units_and_criterion_use(admin: httpx.Client, server):
    got = admin.get("/metrics")
    assert got.status_code == 200
    assert got.json() == [m.model_dump() for m in METRICS]
    by_name = {m["name"]: m for m in got.json()}
    assert by_name["rms_error_n"]["unit"] == "N" and by_name["rms_error_n"]["criterion"] is True
    assert by_name["gain_db_at_hz"]["at_hz"] is True
    assert server.client().get("/metrics").status_code == 401


def test_channels_are_the_registry_in_record_order(admin: httpx.Client, server):
    got = admin.get("/channels")
    assert got.status_code == 200
    assert [(c["name"], c["unit"], c["description"]) for c in got.json()] == [(c.name, c.unit, c.description) for c in REGISTRY]
    assert server.client().get("/channels").status_code == 401

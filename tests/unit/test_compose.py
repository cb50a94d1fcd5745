"""docker-compose.yml (no docker here: parsed as YAML): the console and PostgreSQL by default, and
the optional profile ``dask`` with a scheduler and two workers from the console's image, the
console pointed at the scheduler by ``LOADSIM_DASK_SCHEDULER`` (empty when unset: a local cluster)."""

from __future__ import annotations

import os
import re
import tomllib

import yaml

from loadsim.server.settings import ENV_PREFIX, Settings
from tests.conftest import REPO

SCHEDULER = "tcp://scheduler:8786"


def _compose() -> dict:
    return yaml.safe_load((REPO / "docker-compose.yml").read_text())


def test_the_dask_profile_has_a_scheduler_and_two_workers_of_the_consoles_image():
    services = _compose()["services"]
    console, scheduler, worker = services["console"], services["scheduler"], services["worker"]
    assert "profiles" not in console and "profiles" not in services["db"]  # the default deployment is unchanged
    for service in (scheduler, worker):
        assert service["profiles"] == ["dask"]
        assert (service["image"], service["build"]) == (console["image"], console["build"]) == ("loadsim", ".")
    assert scheduler["command"][:2] == ["dask", "scheduler"] and "8786" in scheduler["command"]
    assert worker["command"] == ["dask", "worker", SCHEDULER] and worker["deploy"]["replicas"] == 2
    assert worker["depends_on"] == ["scheduler"]
    # the scheduler's port stays inside the compose network; only its dashboard is on loopback
    assert all(port.startswith("127.0.0.1:") for port in scheduler.get("ports", []))


def test_the_console_takes_the_scheduler_from_the_variable_and_runs_locally_without_it(monkeypatch, tmp_path):
    environment = _compose()["services"]["console"]["environment"]
    assert environment["LOADSIM_DASK_SCHEDULER"] == "${LOADSIM_DASK_SCHEDULER:-}"
    readme = (REPO / "README.md").read_text()
    assert f"LOADSIM_DASK_SCHEDULER={SCHEDULER} docker compose --profile dask up -d" in readme, "README: how to start the dask profile"
    for name in list(os.environ):
        if name.startswith(ENV_PREFIX):
            monkeypatch.delenv(name)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("LOADSIM_DASK_SCHEDULER", "")  # what compose passes when the variable is unset
    assert Settings.from_environment().dask_scheduler is None
    monkeypatch.setenv("LOADSIM_DASK_SCHEDULER", SCHEDULER)
    assert Settings.from_environment().dask_scheduler == SCHEDULER


def test_the_image_installs_the_dask_commands():
    """The image installs the project, whose dependencies give ``dask scheduler`` and ``dask worker``."""
    assert "pip install --no-cache-dir -e ." in (REPO / "Dockerfile").read_text()
    dependencies = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    assert {"dask", "distributed"} <= {re.split(r"[<>=\[ ]", entry, maxsplit=1)[0] for entry in dependencies}

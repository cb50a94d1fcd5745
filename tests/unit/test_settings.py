"""The server's settings: flags over ``LOADSIM_*`` variables over defaults, one-line errors
naming the flag or the variable, every setting documented; ``loadsim serve`` refuses bad
values and a corrupted database with one line before it starts anything."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from loadsim.errors import ConfigError
from loadsim.server.settings import ENV_PREFIX, Settings
from tests.conftest import REPO


@pytest.fixture
def clean_env(monkeypatch, tmp_path):
    for name in list(os.environ):
        if name.startswith(ENV_PREFIX):
            monkeypatch.delenv(name)
    monkeypatch.chdir(tmp_path)
    return monkeypatch


def test_a_flag_wins_over_the_environment_which_wins_over_the_default(clean_env, tmp_path):
    assert Settings.from_environment().port == 8000
    clean_env.setenv("LOADSIM_PORT", "9001")
    clean_env.setenv("LOADSIM_SECURE_COOKIES", "true")
    clean_env.setenv("LOADSIM_CORS_ORIGINS", "https://a.example, http://b.example:8080")
    clean_env.setenv("LOADSIM_DATA_DIR", str(tmp_path / "lab"))
    settings = Settings.from_environment(port=None, secure_cookies=None)  # flags not given
    assert (settings.port, settings.secure_cookies) == (9001, True)
    assert settings.cors_origins == ["https://a.example", "http://b.example:8080"]
    assert settings.data_dir == tmp_path / "lab" and settings.data_dir.is_dir()
    assert settings.database_url == f"sqlite:///{tmp_path / 'lab' / 'loadsim.db'}"
    assert settings.log_file == tmp_path / "lab" / "loadsim.log"
    flagged = Settings.from_environment(port="9002", secure_cookies=False, trusted_proxies="10.0.0.1,10.0.0.2")
    assert (flagged.port, flagged.secure_cookies, flagged.trusted_proxies) == (9002, False, ["10.0.0.1", "10.0.0.2"])


@pytest.mark.parametrize(
    ("env", "flags", "message"),
    [
        ({"LOADSIM_PORT": "abc"}, {}, "LOADSIM_PORT='abc': Input should be a valid integer"),
        ({"LOADSIM_PORT": "abc"}, {"port": "0"}, "--port='0': Input should be greater than or equal to 1"),
        ({"LOADSIM_SECURE_COOKIES": "maybe"}, {}, "LOADSIM_SECURE_COOKIES='maybe': Input should be a valid boolean"),
        ({}, {"log_format": "xml"}, "--log-format='xml': Input should be 'plain' or 'json'"),
        ({"LOADSIM_CORS_ORIGINS": "evil.example"}, {}, "LOADSIM_CORS_ORIGINS='evil.example': 'evil.example' is not an origin"),
        ({}, {"io": "tcp://x"}, "--io='tcp://x': expected sim or udp://HOST:PORT"),
        ({"LOADSIM_DATABASE_URL": "mysql://u:secret@h/db"}, {}, "LOADSIM_DATABASE_URL='mysql://u:***@h/db': database URL"),
    ],
)
def test_a_bad_value_is_one_line_naming_the_flag_or_the_variable(clean_env, env, flags, message):
    for name, value in env.items():
        clean_env.setenv(name, value)
    with pytest.raises(ConfigError) as refused:
        Settings.from_environment(**flags)
    text = str(refused.value)
    assert text.startswith(message) and "\n" not in text and "secret" not in text


def test_every_setting_is_in_the_readme_table_with_its_variable_and_flag():
    readme = (REPO / "README.md").read_text()
    rows = {m.group(1): m.group(2) for m in re.finditer(r"^\| `(LOADSIM_[A-Z_]+)` \| (`--[^|]+) \|", readme, re.MULTILINE)}
    for name in Settings.model_fields:
        variable = f"{ENV_PREFIX}{name.upper()}"
        assert variable in rows, f"{variable} is not in the README's settings table"
        assert f"`--{name.replace('_', '-')}`" in rows[variable]
    assert len(rows) == len(Settings.model_fields)


def serve(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    environment = {k: v for k, v in os.environ.items() if not k.startswith(ENV_PREFIX)} | (env or {})
    command = [sys.executable, "-m", "loadsim.cli.main", "serve", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=120, env=environment)


def test_serve_with_a_bad_variable_exits_with_one_line(tmp_path):
    out = serve("--data-dir", str(tmp_path), env={"LOADSIM_PORT": "abc"})
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.splitlines() == [
        "loadsim serve: LOADSIM_PORT='abc': Input should be a valid integer, unable to parse string as an integer"
    ]


def test_serve_on_a_corrupted_database_exits_with_one_line_before_announcing_the_console(tmp_path):
    (tmp_path / "loadsim.db").write_bytes(os.urandom(64 * 1024))
    out = serve("--data-dir", str(tmp_path), "--port", "1", "--log-level", "error")
    assert out.returncode == 2 and "console on" not in out.stdout
    assert out.stderr.splitlines() == [f"loadsim serve: database sqlite:///{tmp_path}/loadsim.db: file is not a database"], out.stderr
    assert not (tmp_path / "worker.log").exists()  # nothing was started

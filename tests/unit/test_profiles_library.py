"""Tests of reading profile files and the shipped thesis library."""

import json
from pathlib import Path

import numpy as np
import pytest

from loadsim.errors import ConfigError
from loadsim.profiles import list_profiles, load_profile, profiles_dir, sample_profile

REPOSITORY_PROFILES_DIR = Path(__file__).resolve().parents[2] / "profiles"
THESIS_PROFILES = [
    "disturbance-rejection",
    "disturbance-rejection-5kn",
    "force-tracking-chirp",
    "loading-3kn-5hz",
    "loading-7p5kn-1hz",
    "loading-10kn-1hz",
    "open-loop-validation",
]


@pytest.fixture(autouse=True)
def _no_profiles_dir_override(monkeypatch):
    monkeypatch.delenv("LOADSIM_PROFILES_DIR", raising=False)


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def test_profiles_dir_defaults_to_the_repository_library(monkeypatch, tmp_path):
    assert profiles_dir() == REPOSITORY_PROFILES_DIR
    monkeypatch.setenv("LOADSIM_PROFILES_DIR", str(tmp_path))
    assert profiles_dir() == tmp_path


@pytest.mark.parametrize("key", THESIS_PROFILES)
def test_shipped_thesis_profiles_load_and_sample(key):
    profile = load_profile(REPOSITORY_PROFILES_DIR / "thesis" / f"{key}.yaml")
    assert "Akova 2014" in profile.description
    samples = sample_profile(profile, 1e-3)
    assert len(samples.time_s) == round(profile.duration_s / 1e-3) + 1
    assert np.isfinite(samples.reference).all() and np.isfinite(samples.test_velocity_mm_s).all()


def test_list_profiles_finds_the_thesis_library():
    keys = [key for key, _ in list_profiles()]
    assert {f"thesis/{key}" for key in THESIS_PROFILES} <= set(keys)
    assert not any(key.startswith(("benches/", "plans/")) for key in keys)


def test_thesis_profile_contents():
    profiles = dict(list_profiles())
    preloaded = sample_profile(profiles["thesis/disturbance-rejection-5kn"], 1e-3)
    np.testing.assert_allclose(preloaded.reference, 5000)
    assert np.max(np.abs(preloaded.test_position_mm)) == pytest.approx(5, rel=1e-3)
    assert preloaded.test_position_mm[0] == 0 and preloaded.test_position_mm[-1] == pytest.approx(0, abs=1e-12)
    chirp = sample_profile(profiles["thesis/force-tracking-chirp"], 1e-3)
    assert np.max(np.abs(chirp.reference)) == pytest.approx(1000, rel=1e-3)
    assert not chirp.test_position_mm.any()
    loading = profiles["thesis/loading-7p5kn-1hz"]
    assert (loading.duration_s, loading.reference[0].amplitude, loading.reference[0].freq_hz) == (10, 7500, 1)
    open_loop = profiles["thesis/open-loop-validation"]
    assert open_loop.mode == "open_loop" and open_loop.reference[0].amplitude == 3


def test_table_points_from_a_csv_file(tmp_path):
    _write(tmp_path / "data" / "ramp.csv", "time_s,value\n0,0\n1,100\n\n2.5,-50\n")
    path = _write(
        tmp_path / "table.yaml",
        "name: table\nreference:\n  - {type: table, file: data/ramp.csv, duration_s: 3}\n",
    )
    profile = load_profile(path)
    assert profile.reference[0].points == [(0, 0), (1, 100), (2.5, -50)]
    samples = sample_profile(profile, 1e-3)
    assert samples.reference[500] == pytest.approx(50)
    assert samples.reference[-1] == -50


def test_json_profile(tmp_path):
    data = {"name": "json", "reference": [{"type": "ramp", "duration_s": 2, "to": 10}]}
    profile = load_profile(_write(tmp_path / "ramp.json", json.dumps(data)))
    assert profile.duration_s == 2


@pytest.mark.parametrize(
    ("name", "text", "expected"),
    [
        (
            "chirp.yaml",
            "name: c\nreference:\n  - {type: chirp, duration_s: 1, amplitude: 1, start_hz: 1, end_hz: 500}\n",
            "chirp.yaml: reference.0.end_hz: Input should be less than or equal to 200",
        ),
        ("broken.yaml", "name: [unclosed\n", "broken.yaml: invalid YAML:"),
        ("broken.json", '{"name": ', "broken.json: invalid JSON at line 1"),
        ("list.yaml", "- 1\n- 2\n", "list.yaml: expected a mapping"),
        (
            "nan.yaml",
            "name: n\nreference:\n  - {type: step, duration_s: .nan, value: 1}\n",
            "nan.yaml: reference.0.duration_s: Input should be a finite number",
        ),
        (
            "missing-csv.yaml",
            "name: t\nreference:\n  - {type: table, file: nowhere.csv}\n",
            "missing-csv.yaml: reference.0.file: cannot read nowhere.csv",
        ),
        (
            "both.yaml",
            "name: t\nreference:\n  - {type: table, file: x.csv, points: [[0, 0], [1, 1]]}\n",
            "both.yaml: reference.0: give either points or file, not both",
        ),
        ("profile.txt", "name: t\n", "profile.txt: unsupported file type '.txt'"),
    ],
)
def test_broken_files_raise_config_error_naming_the_file(tmp_path, name, text, expected):
    with pytest.raises(ConfigError) as caught:
        load_profile(_write(tmp_path / name, text))
    message = str(caught.value)
    assert message.startswith(expected)
    assert "\n" not in message


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match=r"^absent\.yaml: cannot read the file"):
        load_profile(tmp_path / "absent.yaml")


@pytest.mark.parametrize(
    ("csv_text", "expected"),
    [
        ("0,0\n1,1\n", "must start with a header row"),
        ("time_s,value\n0,0\n1,one\n", "bad.csv line 3: expected time_s,value"),
        ("time_s,value\n0,0,0\n", "bad.csv line 2: expected time_s,value"),
    ],
)
def test_bad_csv_table(tmp_path, csv_text, expected):
    _write(tmp_path / "bad.csv", csv_text)
    path = _write(tmp_path / "t.yaml", "name: t\nreference:\n  - {type: table, file: bad.csv}\n")
    with pytest.raises(ConfigError, match=r"^t\.yaml: reference\.0\.file: ") as caught:
        load_profile(path)
    assert expected in str(caught.value)


def test_csv_table_values_are_validated(tmp_path):
    _write(tmp_path / "big.csv", "time_s,value\n0,0\n1,90000\n")
    path = _write(tmp_path / "big.yaml", "name: t\nreference:\n  - {type: table, file: big.csv}\n")
    with pytest.raises(ConfigError, match=r"^big\.yaml: reference\.0\.points\.1: 90000 N exceeds the 50000 N limit"):
        load_profile(path)


def test_list_profiles_recurses_and_skips_benches_and_plans(tmp_path):
    profile = "name: p\nreference:\n  - {type: hold, duration_s: 1}\n"
    _write(tmp_path / "top.yaml", profile)
    _write(tmp_path / "group" / "nested.yml", profile)
    _write(tmp_path / "group" / "data.csv", "time_s,value\n")
    _write(tmp_path / "benches" / "rig.yaml", "not: a profile\n")
    _write(tmp_path / "plans" / "battery.yaml", "name: a plan\nsteps: []\n")
    assert [key for key, _ in list_profiles(tmp_path)] == ["group/nested", "top"]


def test_list_profiles_reports_a_broken_file(tmp_path):
    _write(tmp_path / "bad.yaml", "name: p\n")
    with pytest.raises(ConfigError, match=r"^bad\.yaml: reference: Field required"):
        list_profiles(tmp_path)


def test_list_profiles_uses_the_environment_override(monkeypatch, tmp_path):
    _write(tmp_path / "only.json", json.dumps({"name": "o", "reference": [{"type": "hold", "duration_s": 1}]}))
    monkeypatch.setenv("LOADSIM_PROFILES_DIR", str(tmp_path))
    assert [key for key, _ in list_profiles()] == ["only"]


def test_list_profiles_missing_directory(tmp_path):
    with pytest.raises(ConfigError, match="profile directory not found"):
        list_profiles(tmp_path / "nope")

"""The shipped identification experiments: profiles that name the bench they are meant for and
the bench keys they inform, plans that run them in order, and the warning a profile gives on
another bench (simulate, check)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from pydantic import BaseModel

from loadsim.analysis.predict import predict
from loadsim.physics.bench import BenchConfig, load_bench
from loadsim.physics.saturation import check_profile
from loadsim.plans.schema import load_plan
from loadsim.profiles import list_profiles, load_profile
from tests.conftest import REPO

EXPERIMENTS = sorted((REPO / "profiles" / "identification").glob("*.yaml"))
BENCH_FILES = {load_bench(path).name: path for path in sorted((REPO / "profiles" / "benches").glob("*.yaml"))}
DEFAULT_BENCH = load_bench()


def _is_bench_key(key: str) -> bool:
    """Whether ``key`` (``section.key``) names a value of the bench configuration."""

    def section(field) -> bool:
        return field is not None and isinstance(field.annotation, type) and issubclass(field.annotation, BaseModel)

    model: type[BaseModel] = BenchConfig
    *sections, leaf = key.split(".")
    for name in sections:
        if not section(model.model_fields.get(name)):
            return False
        model = model.model_fields[name].annotation
    return leaf in model.model_fields and not section(model.model_fields[leaf])


def _bench_of(profile) -> BenchConfig:
    return load_bench(BENCH_FILES[profile.bench]) if profile.bench else DEFAULT_BENCH


def test_there_are_four_experiments_and_each_informs_real_bench_keys_on_a_shipped_bench():
    assert [path.stem for path in EXPERIMENTS] == ["article-motion-sweep", "force-sweep-held-article", "rest", "valve-chirp-free-piston"]
    for path in EXPERIMENTS:
        profile = load_profile(path)
        assert profile.informs, path.name
        assert all(_is_bench_key(key) for key in profile.informs), (path.name, profile.informs)
        assert profile.bench is None or profile.bench in BENCH_FILES, (path.name, profile.bench)
    assert not _is_bench_key("valve.no_such_key") and not _is_bench_key("valve") and not _is_bench_key("nowhere.pressure_mpa")


@pytest.mark.parametrize("path", EXPERIMENTS, ids=lambda p: p.stem)
def test_each_experiment_stays_off_the_valve_limits_and_inside_the_stroke_on_its_bench(path):
    """A saturated record identifies the limit, not the model."""
    profile = load_profile(path)
    bench = _bench_of(profile)
    if profile.mode == "force":
        assert check_profile(bench, profile).feasible
    record = predict(bench, profile)
    command_v = record.channel("command_v")
    assert np.max(np.abs(command_v)) < 0.9 * bench.valve.max_command_v
    assert np.max(np.abs(record.channel("load_position_mm"))) < 0.5 * bench.interlocks.soft_stroke_mm


def test_the_plans_run_the_experiments_of_their_bench_in_order():
    library = dict(list_profiles())
    loaded = load_plan(REPO / "profiles" / "plans" / "identification.yaml")
    free = load_plan(REPO / "profiles" / "plans" / "identification-free-piston.yaml")
    assert [s.profile_key for s in loaded.steps] == [
        "identification/rest",
        "identification/force-sweep-held-article",
        "identification/article-motion-sweep",
    ]
    assert [s.profile_key for s in free.steps] == ["identification/rest", "identification/valve-chirp-free-piston"]
    for plan, bench_file in ((loaded, "metu-2014.yaml"), (free, "metu-2014-free-piston.yaml")):
        bench_name = load_bench(REPO / "profiles" / "benches" / bench_file).name
        for step in plan.steps:
            assert library[step.profile_key].bench_warnings(bench_name) == [], (plan.name, step.name)


def test_a_profile_warns_on_another_bench_only():
    chirp = load_profile(REPO / "profiles" / "identification" / "valve-chirp-free-piston.yaml")
    assert chirp.bench_warnings(chirp.bench) == []
    [warning] = chirp.bench_warnings(DEFAULT_BENCH.name)
    assert chirp.bench in warning and DEFAULT_BENCH.name in warning
    assert load_profile(REPO / "profiles" / "identification" / "rest.yaml").bench_warnings("any bench") == []


def test_simulate_and_check_warn_when_the_profile_names_another_bench():
    def cli(*args):
        return subprocess.run([sys.executable, "-m", "loadsim.cli.main", *map(str, args)], capture_output=True, text=True, timeout=300)

    chirp = REPO / "profiles" / "identification" / "valve-chirp-free-piston.yaml"
    shown = cli("simulate", chirp)
    assert shown.returncode == 0 and shown.stdout.startswith("warning: “Identification: open-loop valve chirp, free piston” is meant for")
    on_its_bench = json.loads(cli("simulate", chirp, "--bench", BENCH_FILES[load_profile(chirp).bench], "--json").stdout)
    assert on_its_bench["warnings"] == []
    sweep = REPO / "profiles" / "identification" / "force-sweep-held-article.yaml"
    checked = json.loads(cli("check", sweep, "--set", "supply.pressure_mpa=14", "--set", "name=another bench", "--json").stdout)
    assert checked["feasible"] and checked["warnings"] == [
        f"“{load_profile(sweep).name}” is meant for the bench “{DEFAULT_BENCH.name}”, not “another bench”"
    ]

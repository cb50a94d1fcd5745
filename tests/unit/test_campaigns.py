"""Campaigns: the specification's errors, reproducible draws, execution on local and separately
started Dask clusters against a brute-force loop, the summaries and ``loadsim campaign run``."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from loadsim.analysis.metrics import run_metrics
from loadsim.analysis.predict import predict
from loadsim.campaigns import load_campaign, sample_parameters
from loadsim.campaigns.execute import run_campaign
from loadsim.campaigns.sampling import sample_seed
from loadsim.campaigns.spec import Budget
from loadsim.campaigns.summary import first_order_index, spearman, summarize, total_indices, wilson_interval
from loadsim.cli.main import main
from loadsim.errors import ConfigError
from loadsim.physics.bench import load_bench
from loadsim.physics.saturation import check_profile
from tests.conftest import REPO
from tests.dask_loopback import start_dask, start_scheduler, stop_dask

#: A 6 kN 1 Hz sine as the shipped one, shortened so that tens of samples take seconds.
SHORT_6KN = {
    "name": "6 kN 1 Hz, short",
    "mode": "force",
    "fade_in_s": 0.5,
    "fade_out_s": 0.5,
    "reference": [{"type": "sine", "duration_s": 2, "amplitude": 6000, "freq_hz": 1}],
}
SMALL = {
    "name": "small study",
    "parameters": {
        "supply.pressure_mpa": {"distribution": "uniform", "tolerance": "±5 %"},
        "valve.rated_flow_l_min": {"distribution": "normal", "std": "5 %", "lower": 21, "upper": 29},
        "spring.stiffness_n_per_mm": {"distribution": "triangular", "tolerance": 113},
        # a rod up to 64 mm in a 60 mm bore: some samples make no bench
        "cylinder.rod_diameter_mm": {"distribution": "uniform", "low": 20, "high": 64},
    },
    "seed": 7,
    "samples": 40,
    "profiles": ["short-6kn.yaml", "thesis/loading-3kn-5hz"],
    "criteria": [{"metric": "saturated_fraction", "upper": 0.0}, {"metric": "rms_error_n", "upper": 160}],
}


def write_spec(folder: Path, spec: dict, name: str = "spec.yaml") -> Path:
    (folder / "short-6kn.yaml").write_text(yaml.safe_dump(SHORT_6KN), encoding="utf-8")
    path = folder / name
    path.write_text(json.dumps(spec) if name.endswith(".json") else yaml.safe_dump(spec, allow_unicode=True), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    return load_campaign(write_spec(tmp_path_factory.mktemp("campaign"), SMALL))


@pytest.fixture(scope="module")
def on_two(small):
    """The small study on a local cluster of two processes (default batch size)."""
    return run_campaign(small, workers=2)


def _with(**changes) -> dict:
    spec = json.loads(json.dumps(SMALL))
    for dotted, value in changes.items():
        *path, last = dotted.split("/")
        target = spec
        for part in path:
            target = target[int(part) if isinstance(target, list) else part]
        key = int(last) if isinstance(target, list) else last
        if value is None:
            del target[key]
        else:
            target[key] = value
    return spec


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"parameters/valve.rated_flw_l_min": {"distribution": "uniform", "tolerance": "1 %"}}, "parameters.valve.rated_flw_l_min"),
        ({"parameters/supply.pressure_mpa/tolerance": "five %"}, "parameters.supply.pressure_mpa.uniform.tolerance"),
        ({"parameters/supply.pressure_mpa/low": 11}, "parameters.supply.pressure_mpa.uniform"),
        ({"parameters/supply.pressure_mpa/distribution": "lognormal"}, "parameters.supply.pressure_mpa"),
        ({"parameters/spring.stiffness_n_per_mm/mode": 2000}, "parameters.spring.stiffness_n_per_mm: mode (2000)"),
        (
            {"parameters/valve.rated_flow_l_min/lower": 40, "parameters/valve.rated_flow_l_min/upper": 50},
            "parameters.valve.rated_flow_l_min: lower .. upper leave no probability",
        ),
        ({"parameters/valve.rated_flow_l_min/lower": 30}, "parameters.valve.rated_flow_l_min.normal: lower (30) must be below upper"),
        ({"parameters/controller": {"distribution": "uniform", "low": 1, "high": 2}}, "parameters.controller"),
        ({"criteria/0/metric": "saturation"}, "criteria.0.metric"),
        ({"samples": 0}, "samples"),
        ({"budget": {"max_samples": 10}}, "samples: 40 is above budget.max_samples (10)"),
        ({"seed": None}, "a Monte Carlo study needs seed (or give sizing for a sizing study)"),
        (
            {"sizing": {"grid": {"supply.pressure_mpa": [12, 16]}, "cost": {"power_price_per_kw": 1}}},
            "a sizing study sweeps its candidates",
        ),
        ({"profiles": ["thesis/no-such-profile"]}, "profiles.0: no library profile"),
        ({"profiles": ["thesis/open-loop-validation"]}, "profiles.0: thesis/open-loop-validation is an open-loop profile"),
        ({"bench": "missing.yaml"}, "bench: "),
    ],
)
def test_spec_errors_name_the_field(tmp_path, changes, field):
    with pytest.raises(ConfigError) as caught:
        load_campaign(write_spec(tmp_path, _with(**changes)))
    message = str(caught.value)
    assert message.startswith("spec.yaml: ") and field in message, message
    assert "\n" not in message


def test_json_spec_and_the_shipped_study_load(tmp_path):
    assert load_campaign(write_spec(tmp_path, SMALL, "spec.json")).parameter_names == tuple(SMALL["parameters"])
    shipped = load_campaign(REPO / "profiles" / "campaigns" / "thesis-tolerance.yaml")
    assert [label for label, _ in shipped.profiles] == ["thesis/loading-6kn-1hz", "thesis/loading-3kn-5hz"]
    assert shipped.nominals == {"supply.pressure_mpa": 12.0, "valve.rated_flow_l_min": 25.0, "spring.stiffness_n_per_mm": 1130.0}
    nominal = check_profile(load_bench(), shipped.profiles[0][1]).min_margin
    assert 0.002 < nominal < 0.006  # "about +0.4 %", the edge the study is about


def test_draws_are_per_sample_and_follow_their_distributions(small, tmp_path):
    draws = [sample_parameters(small, i) for i in range(2000)]
    assert sample_parameters(small, 1234) == draws[1234]  # whatever ran before it
    supply = np.array([d["supply.pressure_mpa"] for d in draws])
    flow = np.array([d["valve.rated_flow_l_min"] for d in draws])
    spring = np.array([d["spring.stiffness_n_per_mm"] for d in draws])
    assert supply.min() >= 11.4 and supply.max() <= 12.6 and abs(supply.mean() - 12) < 0.03
    assert flow.min() >= 21 and flow.max() <= 29 and abs(flow.std() - 1.25) < 0.1
    assert spring.min() >= 1017 and spring.max() <= 1243 and abs(np.median(spring) - 1130) < 5
    other = load_campaign(write_spec(tmp_path, _with(seed=8)))
    assert sample_parameters(other, 0) != draws[0]


def test_wilson_interval_and_rank_correlation():
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson_interval(0, 0) == (None, None)
    x = np.arange(20.0)
    assert spearman(x, np.exp(x)) == pytest.approx(1.0)
    assert spearman(x, -(x**3)) == pytest.approx(-1.0)
    assert spearman(x, np.ones_like(x)) is None


@pytest.mark.parametrize("seed", range(5))
def test_first_order_and_total_indices_of_a_linear_metric_are_its_shares_of_the_variance(seed):
    """y = 4 a + b, a and b uniform: S_a = 16/17 and S_b = 1/17 within 0.03 from 2000 samples (T_a
    within 0.1, T_b within 0.02), an unrelated parameter's within 0.02 of 0; a parameter of three
    values is grouped by value; a pure interaction has no first-order index and total indices near 1."""
    rng = np.random.default_rng(seed)
    a, b, c = rng.random((3, 2000))
    y = 4 * a + b
    assert first_order_index(a, y) == pytest.approx(16 / 17, abs=0.03)
    assert first_order_index(b, y) == pytest.approx(1 / 17, abs=0.03)
    assert first_order_index(c, y) < 0.02
    levels = np.repeat([1.0, 2.0, 3.0], 1000)
    assert first_order_index(levels, levels + rng.normal(0, 1, 3000)) == pytest.approx((2 / 3) / (2 / 3 + 1), abs=0.03)
    assert first_order_index(a[:10], y[:10]) is None and first_order_index(np.ones(100), y[:100]) is None
    totals = total_indices({"a": a, "b": b, "c": c}, y)  # no interaction: the total indices are the first-order ones
    # the pick-freeze on neighbours is noisier than the binning: over 40 seeds T_a's error had a sd of 0.028 (max 0.09), T_b's 0.002
    assert totals["a"] == pytest.approx(16 / 17, abs=0.1) and totals["b"] == pytest.approx(1 / 17, abs=0.02) and totals["c"] < 0.02
    product = (a - 0.5) * (b - 0.5)  # all interaction: no first-order effect, every total one
    assert first_order_index(a, product) < 0.02 and first_order_index(b, product) < 0.02
    assert all(value > 0.9 for value in total_indices({"a": a, "b": b}, product).values())
    assert total_indices({"a": a[:10]}, y[:10]) == {"a": None}


def test_same_seed_gives_identical_results_on_one_and_two_workers(small, on_two):
    on_one = run_campaign(small, workers=1, batch_size=7)
    assert on_one.workers == 1 and on_two.workers == 2 and on_one.batch_size != on_two.batch_size
    assert on_one.samples == on_two.samples
    assert {k: v for k, v in summarize(on_one).items() if k != "wall_s"} == {k: v for k, v in summarize(on_two).items() if k != "wall_s"}


def test_campaign_metrics_equal_a_brute_force_loop(small, on_two):
    """Each sample against its own bench built with ``--set`` overrides, checked and predicted here."""
    assert [s.index for s in on_two.samples] == list(range(40))
    compared = 0
    for sample in on_two.samples:
        try:
            bench = load_bench(None, [f"{key}={value!r}" for key, value in sample.parameters.items()])
        except ConfigError as exc:
            assert sample.status == "invalid" and "rod_diameter_mm" in str(exc) and "rod_diameter_mm" in sample.reason
            continue
        assert sample.status == "ok", sample.reason
        for label, profile in small.profiles:
            metrics = run_metrics(predict(bench, profile), bench.valve.max_command_v)
            expected = {k: metrics[k] for k in ("rms_error_n", "max_abs_error_n", "rms_error_true_n", "saturated_fraction", "peak_force_n")}
            expected["feasibility_margin"] = check_profile(bench, profile).min_margin
            got = {name.split(":", 1)[1]: v for name, v in sample.metrics.items() if name.startswith(f"{label}:")}
            assert got == expected
            assert sample.profile_passed[label] == (expected["saturated_fraction"] <= 0 and expected["rms_error_n"] <= 160)
        compared += 1
    assert 20 <= compared < 40  # some samples were invalid benches, most were not


def test_an_invalid_combination_is_recorded_not_a_crash(on_two):
    invalid = [s for s in on_two.samples if s.status == "invalid"]
    assert invalid and all("rod_diameter_mm" in s.reason and "piston_diameter_mm" in s.reason for s in invalid)
    assert all(s.parameters["cylinder.rod_diameter_mm"] >= 60 for s in invalid)
    summary = summarize(on_two)
    assert summary["samples"] == 40 and summary["valid"] == 40 - len(invalid)
    assert 0 <= summary["passed"] <= summary["valid"]
    lo, hi = summary["pass_probability_ci95"]
    assert lo <= summary["pass_probability"] <= hi


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_separately_started_scheduler_and_workers(small, on_two, tmp_path):
    """On loopback: results equal the local cluster's, a killed worker loses no sample, cancel
    keeps what finished, and a task that fails twice records its samples as failed."""
    from distributed import Client

    address, scheduler = start_scheduler(tmp_path)
    worker = doomed = None
    try:
        worker = start_dask("worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard", log=tmp_path / "w.log")
        doomed = start_dask("worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard", log=tmp_path / "w2.log")
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=120)
        with pytest.raises(ConfigError, match="--workers sizes the local cluster"):
            run_campaign(small, scheduler=address, workers=2)
        kills = []

        def kill_one_worker(done: int, total: int) -> None:
            if not kills:
                kills.append(done)
                os.killpg(doomed.pid, signal.SIGKILL)

        remote = run_campaign(small.with_samples(24), scheduler=address, batch_size=2, progress=kill_one_worker)
        assert kills and doomed.wait(timeout=10) == -signal.SIGKILL
        assert remote.stopped == "done" and remote.samples == on_two.samples[:24]  # the lost worker's batch ran again
        seen = []
        cancelled = run_campaign(
            small.with_samples(12), scheduler=address, batch_size=1, progress=lambda d, t: seen.append(d), cancelled=lambda: bool(seen)
        )
        assert cancelled.stopped == "cancelled" and 1 <= len(cancelled.samples) < 12
        assert all(s == on_two.samples[s.index] for s in cancelled.samples)  # what finished is kept, whole
        hurried = dataclasses.replace(small, spec=small.spec.model_copy(update={"budget": Budget(max_wall_s=0.001)}))
        out_of_time = run_campaign(hurried, scheduler=address, batch_size=1)
        assert out_of_time.stopped == "budget" and len(out_of_time.samples) < 40
        broken = dataclasses.replace(small.with_samples(3), profiles=(("broken", None),))  # every task raises
        failed = run_campaign(broken, scheduler=address, batch_size=2)
        assert [s.status for s in failed.samples] == ["failed"] * 3
        assert all(s.reason.startswith("task failed twice: AttributeError") for s in failed.samples)
        assert [s.parameters for s in failed.samples] == [s.parameters for s in on_two.samples[:3]]
    finally:
        for process in (doomed, worker, scheduler):
            if process is not None:
                stop_dask(process)


def test_an_unreachable_scheduler_is_one_line(small):
    with pytest.raises(ConfigError, match=r"cannot reach the Dask scheduler at tcp://127\.0\.0\.1:"):
        run_campaign(small, scheduler=f"tcp://127.0.0.1:{_free_port()}")


def test_cli_bad_spec_is_one_line(tmp_path, capsys):
    assert main(["campaign", "run", str(write_spec(tmp_path, _with(**{"criteria/0/metric": "saturation"})))]) == 2
    err = capsys.readouterr().err
    assert err.startswith("loadsim campaign: spec.yaml: criteria.0.metric: ") and err.count("\n") == 1
    assert main(["campaign", "run", str(REPO / "profiles" / "campaigns" / "thesis-tolerance.yaml"), "--samples", "0"]) == 2
    assert "--samples 0" in capsys.readouterr().err
    assert main(["campaign", "run", str(REPO / "profiles" / "campaigns" / "thesis-tolerance.yaml"), "--out", "samples.xlsx"]) == 2
    assert capsys.readouterr().err == "loadsim campaign: --out samples.xlsx: give a file ending in .csv or .parquet\n"


def test_cli_writes_every_sample_as_csv(small, tmp_path, capsys):
    spec, out = write_spec(tmp_path, SMALL), tmp_path / "samples.csv"
    assert main(["campaign", "run", str(spec), "--samples", "6", "--workers", "1", "--json", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    lines = list(csv.reader(out.open(encoding="utf-8")))
    assert lines[0][:8] == ["index", "seed", "verdict", "reason", *small.parameter_names]
    assert [line[0] for line in lines[1:]] == [str(i) for i in range(6)]
    assert [line[2] for line in lines[1:]].count("pass") == summary["passed"]
    supply = lines[0].index("supply.pressure_mpa")
    assert [float(line[supply]) for line in lines[1:]] == [sample_parameters(small, i)["supply.pressure_mpa"] for i in range(6)]


def test_cli_json_on_the_shipped_study_ranks_flow_or_supply_above_the_spring(tmp_path):
    """200 samples of the shipped study: the JSON contract, every sample written as Parquet, and for
    the 6 kN profile a parameter of the valve's speed (flow gain or supply) drives its margin and
    saturation more than the spring."""
    spec = REPO / "profiles" / "campaigns" / "thesis-tolerance.yaml"
    out = subprocess.run(
        [sys.executable, "-m", "loadsim.cli.main", "campaign", "run", str(spec), "--samples", "200", "--workers", "2", "--json",
         "--out", str(tmp_path / "samples.parquet")],
        capture_output=True,
        text=True,
        timeout=900,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    written = pq.read_table(tmp_path / "samples.parquet")
    assert written.num_rows == 200 and written.column("index").to_pylist() == list(range(200))
    assert written.column("seed").to_pylist() == [sample_seed(2014, i) for i in range(200)]
    assert written.column_names[4:7] == ["supply.pressure_mpa", "valve.rated_flow_l_min", "spring.stiffness_n_per_mm"]
    passed = written.column("passed:thesis/loading-6kn-1hz").to_pylist()
    assert written.column("verdict").to_pylist().count("pass") == data["passed"] <= sum(passed) < 200
    assert list(data) == [
        "samples", "valid", "passed", "pass_probability", "pass_probability_ci95", "metrics", "sensitivity", "sensitivity_index",
        "sensitivity_total", "wall_s",
    ]  # fmt: skip
    assert data["samples"] == data["valid"] == 200 and data["wall_s"] > 0
    lo, hi = data["pass_probability_ci95"]
    assert 0 < lo <= data["pass_probability"] <= hi < 1  # the edge profile passes on some benches, not all
    assert all(set(p) == {"p5", "p50", "p95"} and p["p5"] <= p["p50"] <= p["p95"] for p in data["metrics"].values())
    assert data["metrics"]["thesis/loading-3kn-5hz:saturated_fraction"]["p95"] == 0.0
    for metric in ("feasibility_margin", "saturated_fraction"):
        rho = data["sensitivity"][f"thesis/loading-6kn-1hz:{metric}"]
        assert set(rho) == {"supply.pressure_mpa", "valve.rated_flow_l_min", "spring.stiffness_n_per_mm"}
        assert max(abs(rho["valve.rated_flow_l_min"]), abs(rho["supply.pressure_mpa"])) > abs(rho["spring.stiffness_n_per_mm"])
        index = data["sensitivity_index"][f"thesis/loading-6kn-1hz:{metric}"]
        assert all(0 <= value <= 1 for value in index.values()) and sum(index.values()) <= 1.1, index
        assert max(index["valve.rated_flow_l_min"], index["supply.pressure_mpa"]) > index["spring.stiffness_n_per_mm"], index
        total = data["sensitivity_total"][f"thesis/loading-6kn-1hz:{metric}"]
        assert all(index[key] - 0.05 <= total[key] <= 1 for key in total), (index, total)  # the total index holds the first-order one


SIZING = {
    "name": "sizing",
    "bench": str(REPO / "profiles" / "benches" / "metu-2014-rigid-article.yaml"),
    "sizing": {
        "valves": "valves.yaml",
        "cylinders": [{"piston_diameter_mm": 60, "rod_diameter_mm": 30}, {"piston_diameter_mm": 50, "rod_diameter_mm": 52}],
        "grid": {"supply.pressure_mpa": [12, 21]},
        "cost": {"power_price_per_kw": 100},
    },
    "profiles": ["thesis/requirement-5kn-6hz-vd100"],
    "criteria": [{"metric": "feasibility_margin", "lower": 0.0}],
}
VALVES = {"valves": [{"name": "small", "rated_flow_l_min": 25, "rated_drop_mpa": 3.5, "bandwidth_hz": 80, "price": 1000},
                     {"name": "large", "rated_flow_l_min": 40, "rated_drop_mpa": 3.5, "bandwidth_hz": 65, "price": 2000}]}  # fmt: skip


def _sizing(folder: Path, valves=VALVES, **changes) -> Path:
    (folder / "valves.yaml").write_text(yaml.safe_dump(valves), encoding="utf-8")
    spec = json.loads(json.dumps(SIZING))
    spec["sizing"].update(changes)
    return write_spec(folder, spec)


def test_a_sizing_study_sweeps_every_combination_with_its_cost(tmp_path):
    campaign = load_campaign(_sizing(tmp_path))
    assert campaign.sizing and campaign.samples == 2 * 2 * 2
    last = campaign.design(7)  # valves vary slowest, the last grid key fastest
    assert last.label == "large, 50/52 mm, supply.pressure_mpa=21"
    base = load_bench(SIZING["bench"])
    assert last.values["valve.rated_flow_l_min"] == 40 and last.values["supply.pressure_mpa"] == 21
    assert last.values["cylinder.moving_mass_kg"] == pytest.approx(base.cylinder.moving_mass_kg * (50 / 60) ** 2)
    power_kw = 21 * 40 * np.sqrt(21 / 2 / 3.5) / 60
    assert last.cost == pytest.approx(2000 + 100 * power_kw)
    assert sample_parameters(campaign, 7) == last.values
    with pytest.raises(ConfigError, match="--samples: a sizing study runs every combination"):
        campaign.with_samples(3)
    for folder, valves, changes, field in (
        ("a", {"valves": [{"name": "x", "rated_flow_l_min": -1, "rated_drop_mpa": 3.5, "bandwidth_hz": 80, "price": 1}]}, {},
         "sizing.valves: valves.yaml: rated_flow_l_min: Input should be greater than 0"),
        ("b", {"others": []}, {}, "sizing.valves: valves.yaml must hold a non-empty list under valves"),
        ("c", VALVES, {"grid": {"supply.pressure": [12]}}, "sizing.grid.supply.pressure: not a bench value"),
        ("d", VALVES, {"grid": {"supply.pressure_mpa": []}}, "sizing.grid: supply.pressure_mpa: give 1 to 100 values"),
    ):  # fmt: skip
        (tmp_path / folder).mkdir()
        with pytest.raises(ConfigError) as caught:
            load_campaign(_sizing(tmp_path / folder, valves, **changes))
        assert field in str(caught.value), str(caught.value)


def test_the_shipped_sizing_study_finds_the_designs_that_meet_table_2_2():
    """The thesis's design (25 l/min, 60/30 mm, 12 MPa) fails 5 kN at 6 Hz with the article at
    100 mm/s (about 267 mm/s needed, about 221 available); a larger valve or supply passes; the
    Pareto front runs from the cheapest design to the widest margin."""
    spec = REPO / "profiles" / "campaigns" / "thesis-sizing.yaml"
    campaign = load_campaign(spec)
    thesis = next(i for i in range(campaign.samples) if campaign.design(i).label.startswith("25 l/min") and "60/30 mm" in campaign.design(i).label
                  and campaign.design(i).values["supply.pressure_mpa"] == 12)  # fmt: skip
    out = subprocess.run(
        [sys.executable, "-m", "loadsim.cli.main", "campaign", "run", str(spec), "--workers", "2", "--json"],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["samples"] == data["valid"] == 27 and len(data["designs"]) == 27
    rows = {row["index"]: row for row in data["designs"]}
    assert not rows[thesis]["passed"] and "thesis/requirement-5kn-6hz-vd100" in rows[thesis]["failed_profiles"]
    assert "thesis/requirement-1kn-10hz-vd100" not in rows[thesis]["failed_profiles"]
    requirement = dict(campaign.profiles)["thesis/requirement-5kn-6hz-vd100"]
    check = check_profile(load_bench(REPO / "profiles" / "benches" / "metu-2014-rigid-article.yaml"), requirement)
    worst = max((v for v in check.violations if v.direction == "extension"), key=lambda v: v.required_speed_mm_s)
    assert 260 < worst.required_speed_mm_s < 275 and 215 < worst.limit_speed_mm_s < 230, worst
    same_cylinder = [row for row in data["designs"] if "60/30 mm" in row["design"] and row["passed"]]
    assert same_cylinder and all(row["margin"] >= 0 for row in same_cylinder)
    assert any(not row["design"].startswith("25 l/min") for row in same_cylinder)  # a larger valve passes
    costs = [row["cost"] for row in data["designs"]]
    assert costs == sorted(costs)
    front = [rows[i] for i in data["pareto"]]
    assert front[0]["index"] == data["designs"][0]["index"]
    assert all(a["cost"] <= b["cost"] and a["margin"] < b["margin"] for a, b in zip(front, front[1:]))
    assert any(row["passed"] for row in front)

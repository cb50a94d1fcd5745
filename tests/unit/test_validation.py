"""Model validation: a perfect model passes its default bands on records it did not make (other
noise), one parameter 20 % off fails them naming the channel, the bands follow the bench's own
noise, and the CLI and the HTML report say the same."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from loadsim.analysis.predict import predict
from loadsim.analysis.records import Record
from loadsim.analysis.validation import LOAD_PRESSURE, NOISE_RMS_FACTOR, default_bands, validate
from loadsim.channels import column
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig, load_bench
from loadsim.profiles import load_profile
from tests.conftest import BENCHES, REPO

LOADED = load_bench(BENCHES / "metu-2014.yaml")
FREE = load_bench(BENCHES / "metu-2014-free-piston.yaml")
#: The validation set: closed loop on the loaded bench, open loop on the free piston.
CASES = {
    "force sweep": (LOADED, "identification/force-sweep-held-article", "closed"),
    "disturbance rejection": (LOADED, "thesis/disturbance-rejection", "closed"),
    "valve chirp": (FREE, "identification/valve-chirp-free-piston", "open"),
}


def _off(bench: BenchConfig, section: str, key: str, factor: float) -> BenchConfig:
    part = getattr(bench, section)
    return bench.model_copy(update={section: part.model_copy(update={key: getattr(part, key) * factor})})


@pytest.fixture(scope="module")
def records() -> dict[str, Record]:
    """Each case's record as the bench gives it: sensor noise of another seed than the model's."""
    made = {}
    for name, (bench, key, _) in CASES.items():
        noisy = bench.model_copy(update={"simulation": bench.simulation.model_copy(update={"seed": 20261217})})
        made[name] = predict(noisy, load_profile(REPO / "profiles" / f"{key}.yaml"))
    return made


@pytest.mark.parametrize("case", CASES)
def test_the_true_model_passes_its_default_bands(records, case):
    bench, _, mode = CASES[case]
    validation = validate(bench, records[case], case, mode)
    assert validation.passed, [c.as_dict() for c in validation.checks]
    assert validation.measured_frf is not None and validation.model_frf is not None
    assert (
        validation.frf_channels
        == {
            "force sweep": ("force_ref_n", "force_n"),
            "disturbance rejection": ("test_position_mm", "force_n"),
            "valve chirp": ("command_v", "load_velocity_mm_s"),
        }[case]
    )
    assert (validation.linear_frf is not None) == (case == "force sweep")


@pytest.mark.parametrize(
    ("case", "section", "key", "factor", "channel"),
    [
        ("force sweep", "spring", "stiffness_n_per_mm", 1.2, "load_position_mm"),
        ("disturbance rejection", "valve", "rated_flow_l_min", 0.8, "force_n"),
        ("valve chirp", "valve", "bandwidth_hz", 0.8, "spool_v"),
        ("valve chirp", "valve", "rated_flow_l_min", 0.8, "load_position_mm"),
    ],
)
def test_a_parameter_20_percent_off_fails_naming_the_channel(records, case, section, key, factor, channel):
    bench, _, mode = CASES[case]
    validation = validate(_off(bench, section, key, factor), records[case], case, mode)
    assert not validation.passed and channel in validation.failed_channels


def test_the_open_loop_bands_are_the_thesis_ones_widened_to_the_bench_noise(records):
    bands = {b.channel: b for b in default_bands(FREE, records["valve chirp"], "open")}
    assert (bands["load_position_mm"].statistic, bands["load_position_mm"].limit) == ("max_abs", 1.0)
    assert (bands["spool_v"].statistic, bands["spool_v"].limit) == ("max_abs", 0.14)
    # 0.02 MPa on each transducer gives about 0.025 MPa rms on the load pressure: above the thesis's 0.015.
    pressure = bands[LOAD_PRESSURE]
    assert pressure.limit == pytest.approx(NOISE_RMS_FACTOR * 0.02 * np.hypot(1.0, FREE.area_ratio), rel=0.01)
    assert "widened to the bench's sensor noise" in pressure.source
    quiet = FREE.model_copy(update={"sensors": FREE.sensors.model_copy(update={"pressure_noise_std_mpa": 0.001})})
    assert {b.channel: b for b in default_bands(quiet, records["valve chirp"], "open")}[LOAD_PRESSURE].limit == 0.015


def test_records_of_another_period_or_without_a_banded_channel_are_refused(records):
    record = records["valve chirp"]
    with pytest.raises(ConfigError, match="recorded every 0.5 ms, the bench runs every 1 ms"):
        validate(FREE, Record(0.0005, record.samples), "fast.npz", "open")
    samples = record.samples.copy()
    samples[:, column("load_position_mm")] = np.nan
    with pytest.raises(ConfigError, match="no load_position_mm samples"):
        validate(FREE, Record(record.period_s, samples), "partial.npz", "open")


def _cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "loadsim.cli.main", *map(str, args)], capture_output=True, text=True, timeout=300)


def test_validate_on_the_command_line_exits_by_its_verdict_and_writes_the_report(records, tmp_path):
    path = tmp_path / "chirp.npz"
    records["valve chirp"].write(path)
    bench = BENCHES / "metu-2014-free-piston.yaml"
    report = tmp_path / "validation.html"
    good = _cli("validate", path, "--bench", bench, "--open-loop", "--out", report)
    assert good.returncode == 0 and "chirp.npz: PASS" in good.stdout, good.stderr
    html = report.read_text()
    assert "Model validation: METU load simulator (2014), free piston" in html and html.count('class="figure"') == 4
    bad = _cli("validate", path, "--bench", bench, "--open-loop", "--set", "valve.bandwidth_hz=64", "--json")
    assert bad.returncode == 1
    result = json.loads(bad.stdout)
    assert result["passed"] is False
    [record] = result["records"]
    assert {c["channel"]: c["passed"] for c in record["checks"]}["spool_v"] is False
    missing = _cli("validate", tmp_path / "nowhere.npz")
    assert missing.returncode == 2 and missing.stderr.startswith("loadsim validate: ") and "Traceback" not in missing.stderr

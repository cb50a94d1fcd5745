"""``loadsim simulate``, ``frf`` and ``identify`` run as a user would: JSON contracts, record
files, agreement between commands, and one-line errors with exit status 2."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from loadsim.channels import CHANNELS
from tests.conftest import BENCHES, REPO

THESIS = REPO / "profiles" / "thesis"
CHIRP = THESIS / "force-tracking-chirp.yaml"
FREE_PISTON = BENCHES / "metu-2014-free-piston.yaml"
RUN_KEYS = {"rms_error_n", "max_abs_error_n", "rms_error_true_n", "saturated_fraction", "peak_force_n", "duration_s", "samples", "warnings"}


def run(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "loadsim.cli.main", *map(str, args)], capture_output=True, text=True, timeout=300)


def run_json(*args) -> dict:
    out = run(*args, "--json")
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.fixture(scope="module")
def chirp(tmp_path_factory):
    """The force-tracking chirp simulated once, with its metrics at 5 and 10 Hz and its CSV record."""
    path = tmp_path_factory.mktemp("chirp") / "chirp.csv"
    return run_json("simulate", CHIRP, "--at-hz", "5,10", "--out", path), path


@pytest.fixture(scope="module")
def open_loop_record(tmp_path_factory):
    """The open-loop validation run on the free piston, written as NPZ."""
    path = tmp_path_factory.mktemp("open") / "open.npz"
    data = run_json("simulate", THESIS / "open-loop-validation.yaml", "--bench", FREE_PISTON, "--out", path)
    return data, path


def test_simulate_json_contract(chirp):
    """A swept force reference reports the run metrics, the dual-ten figures and gain/phase at --at-hz."""
    data, _ = chirp
    assert set(data) >= RUN_KEYS | {"dual_ten_magnitude_hz", "dual_ten_phase_hz", "dual_ten_bandwidth_hz"}
    assert data["duration_s"] == pytest.approx(60.0, abs=0.01)
    assert data["samples"] == 60_001
    assert data["saturated_fraction"] == 0.0
    assert 900 < data["peak_force_n"] < 1400
    assert 0 < data["rms_error_n"] < data["max_abs_error_n"]
    assert data["dual_ten_bandwidth_hz"] == min(data["dual_ten_magnitude_hz"], data["dual_ten_phase_hz"])
    assert data["dual_ten_phase_hz"] > 10.0  # thesis 5: dual-ten met with F_u
    assert set(data["gain_db_at_hz"]) == set(data["phase_deg_at_hz"]) == {"5", "10"}
    assert abs(data["gain_db_at_hz"]["10"]) < 1.0
    assert -10.0 < data["phase_deg_at_hz"]["10"] < 0.0


def test_simulate_without_reference_ff_loses_phase(chirp):
    """--no-reference-ff: the 10 degree limit holds only to about 5 Hz (thesis 5), below 6 Hz."""
    data = run_json("simulate", CHIRP, "--no-reference-ff", "--at-hz", "10")
    assert data["dual_ten_phase_hz"] < 6.0 < chirp[0]["dual_ten_phase_hz"]
    assert data["phase_deg_at_hz"]["10"] < chirp[0]["phase_deg_at_hz"]["10"] - 10.0


def test_simulate_without_chirp_has_only_run_metrics():
    """A profile without a swept reference reports no dual-ten figures."""
    data = run_json("simulate", THESIS / "disturbance-rejection.yaml")
    assert set(data) == RUN_KEYS


def test_simulate_writes_csv_record(chirp):
    """--out x.csv: the header row is CHANNELS, then one row per sample."""
    data, path = chirp
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    assert tuple(rows[0]) == CHANNELS
    assert len(rows) - 1 == data["samples"]
    assert all(len(row) == len(CHANNELS) for row in rows[1::1000])
    assert float(rows[-1][0]) == pytest.approx((data["samples"] - 1) * 1e-3)


def test_simulate_writes_npz_record(open_loop_record):
    """--out x.npz: one array per channel, as long as the run."""
    data, path = open_loop_record
    with np.load(path) as npz:
        assert set(CHANNELS) <= set(npz.files)
        assert all(npz[name].shape == (data["samples"],) for name in CHANNELS)
        np.testing.assert_allclose(np.abs(npz["command_v"]).max(), 3.0, rtol=1e-3)


def test_open_loop_simulate_has_no_force_error(open_loop_record):
    """An open-loop run reports null force-error metrics (its reference is a command in V)."""
    data, _ = open_loop_record
    assert set(data) == RUN_KEYS
    assert data["rms_error_n"] is None and data["max_abs_error_n"] is None and data["rms_error_true_n"] is None
    assert data["duration_s"] == pytest.approx(10.0, abs=0.01)


def test_frf_on_the_record_agrees_with_simulate(chirp):
    """frf on the written record gives simulate's gain and phase at 5 and 10 Hz (0.1 dB, 1 degree)."""
    data, path = chirp
    frf = run_json("frf", path, "--input", "force_ref_n", "--output", "force_n", "--at-hz", "5,10")
    for f in ("5", "10"):
        assert frf["gain_db_at_hz"][f] == pytest.approx(data["gain_db_at_hz"][f], abs=0.1)
        assert frf["phase_deg_at_hz"][f] == pytest.approx(data["phase_deg_at_hz"][f], abs=1.0)
    assert frf["dual_ten_phase_hz"] == pytest.approx(data["dual_ten_phase_hz"], abs=0.2)


def test_identify_recovers_viscous_friction(open_loop_record):
    """identify on a simulated open-loop free-piston record gives b_p = 6.5 N s/mm within 5 %."""
    _, path = open_loop_record
    data = run_json("identify", path, "--bench", FREE_PISTON)
    assert data["viscous_friction_n_s_per_mm"] == pytest.approx(6.5, rel=0.05)
    assert data["samples"] > 9000


def test_open_loop_replay_has_tiny_residuals(open_loop_record):
    """Replaying a record's command on the bench it came from reproduces it (float32 and one ADC step)."""
    data, path = open_loop_record
    replay = run_json("simulate", "--replay", path, "--replay-mode", "open", "--bench", FREE_PISTON)
    assert replay["samples"] == data["samples"]
    residuals = replay["residuals"]
    assert {"force_n", "command_v", "load_position_mm", "pressure_a_mpa"} <= set(residuals)
    assert residuals["command_v"]["max_abs"] < 1e-5
    assert residuals["load_position_mm"]["max_abs"] < 2e-3  # mm, two encoder counts
    assert residuals["spool_v"]["max_abs"] < 1e-3  # V, one ADC step at most
    assert residuals["pressure_a_mpa"]["rms"] < 1e-3
    assert residuals["load_velocity_mm_s"]["rms"] < 1e-3


@pytest.fixture(scope="module")
def short_chirp_record(tmp_path_factory):
    """Four seconds of a 1 kN chirp (0.5 to 20 Hz) simulated on the shipped bench, sensor noise on, as NPZ."""
    folder = tmp_path_factory.mktemp("fit")
    profile = folder / "chirp.yaml"
    profile.write_text(
        "name: short chirp\nmode: force\nfade_in_s: 0.5\nfade_out_s: 0.5\nreference:\n"
        "  - {type: chirp, duration_s: 4, amplitude: 1000, start_hz: 0.5, end_hz: 20, sweep: linear}\n"
    )
    path = folder / "chirp.npz"
    run_json("simulate", profile, "--out", path)
    return path


def test_identify_fit_json_contract(short_chirp_record):
    """identify --fit replays the record and returns the issue's JSON; the shipped values come back within 3 %."""
    keys = {"valve.bandwidth_hz": 80.0, "spring.stiffness_n_per_mm": 1130.0}
    data = run_json("identify", short_chirp_record, "--fit", ",".join(keys))
    assert set(data) == {"parameters", "correlations", "residual_rms", "warnings", "start"}
    for key, value in keys.items():
        estimate = data["parameters"][key]
        assert set(estimate) == {"value", "ci95", "initial"}
        assert estimate["initial"] == value
        assert estimate["value"] == pytest.approx(value, rel=0.03)
        assert estimate["ci95"][0] < estimate["value"] < estimate["ci95"][1] < 1.1 * value  # coverage: test_estimate.py
    assert set(data["correlations"]) == set(keys) and set(data["correlations"]["valve.bandwidth_hz"]) == set(keys)
    assert data["residual_rms"]["force_n"] == pytest.approx(33.0, rel=0.15)
    assert data["warnings"] == []
    text = run("identify", short_chirp_record, "--fit", "spring.stiffness_n_per_mm", "--max-iterations", "5")
    assert text.returncode == 0 and "closed loop" in text.stdout and "spring.stiffness_n_per_mm" in text.stdout


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (("--fit", "valve.bandwith_hz"), "'valve.bandwith_hz' is not a bench parameter a fit can move"),
        (("--fit", "valve.bandwidth_hz", "--max-iterations", "0"), "--max-iterations must be at least 1"),
        (("--fit", "valve.bandwidth_hz", "--rest", "/nonexistent/rest.npz"), "cannot read the record"),
        (("--fit", "valve.bandwidth_hz", "--set", "controller.period_s=0.002"), "sampled every 1 ms, the bench's control period is 2 ms"),
        (("--rest", "/nonexistent/rest.npz"), "without --fit"),
    ],
)
def test_identify_fit_errors_are_one_line(short_chirp_record, args, fragment):
    """Bad keys, options and records: one line on stderr naming the problem, exit status 2."""
    out = run("identify", short_chirp_record, *args)
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr and out.stderr.count("\n") == 1, out.stderr
    assert fragment in out.stderr


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (("simulate", CHIRP, "--replay", "whatever.npz"), "not both"),
        (("simulate",), "give a PROFILE"),
        (("simulate", THESIS / "disturbance-rejection.yaml", "--at-hz", "5"), "--at-hz needs a chirp"),
        (("simulate", CHIRP, "--at-hz", "five"), "--at-hz"),
        (("simulate", CHIRP, "--at-hz", "-5"), "positive"),
        (("frf", CHIRP.with_suffix(".npz"), "--input", "force_ref_n", "--output", "force_n"), "cannot read the record"),
        (("simulate", "--replay", "/nonexistent/record.npz"), "cannot read the record"),
        (("identify", "/nonexistent/record.csv"), "cannot read the record"),
        (("identify", "a.npz", "b.npz"), "without --fit"),
    ],
)
def test_errors_are_one_line_with_status_2(args, fragment):
    """Usage and input errors: one line on stderr, exit status 2, no traceback."""
    out = run(*args)
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr
    assert out.stderr.count("\n") == 1, out.stderr
    assert fragment in out.stderr


def test_frf_unknown_channel_is_one_line(chirp):
    """An unknown channel name in frf is a one-line error naming it, exit status 2."""
    _, path = chirp
    out = run("frf", path, "--input", "force_ref_n", "--output", "forse_n")
    assert out.returncode == 2
    assert "Traceback" not in out.stderr and out.stderr.count("\n") == 1
    assert "forse_n" in out.stderr

"""The ``loadsim`` command: JSON contracts, exit statuses and one-line errors, run as a user would."""

import json
import shlex
import subprocess
import sys

import pytest

from tests.conftest import BENCHES, REPO

THESIS = REPO / "profiles" / "thesis"


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "loadsim.cli.main", *args], capture_output=True, text=True, timeout=120)


def test_analyze_json_contract():
    out = run("analyze", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    for direction in ("extension", "retraction"):
        d = data[direction]
        for key in ("dc_gain_n_per_v_s", "poles_rad_s", "disturbance_ff_gain_v_per_mm_s", "reference_ff_gain_v_s_per_n"):
            assert key in d
        assert all(len(pole) == 2 for pole in d["poles_rad_s"])
        assert set(d["closed_loop"]) >= {
            "bandwidth_hz",
            "phase_margin_deg",
            "gain_margin_db",
            "dual_ten_magnitude_hz",
            "dual_ten_phase_hz",
            "velocity_error_constant_1_s",
        }
    assert data["extension"]["dc_gain_n_per_v_s"] == pytest.approx(2.53e4, rel=0.01)
    assert data["max_speed_mm_s"]["retraction"] == pytest.approx(198, abs=1)


def test_analyze_follows_overrides_and_bench_files():
    soft = json.loads(run("analyze", "--json", "--set", "spring.stiffness_n_per_mm=565").stdout)
    stiff = json.loads(run("analyze", "--json", "--bench", str(BENCHES / "metu-2014.yaml")).stdout)
    assert soft["extension"]["dc_gain_n_per_v_s"] < stiff["extension"]["dc_gain_n_per_v_s"]


def test_analyze_human_table_names_units():
    out = run("analyze")
    assert out.returncode == 0
    assert "phase margin" in out.stdout and "deg" in out.stdout and "228.8" in out.stdout


def test_limits_json_contract():
    out = run("limits", "--amplitudes-n", "1000,5000", "--test-speed-mm-s", "100", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["test_speed_mm_s"] == 100
    assert [row["amplitude_n"] for row in data["limits"]] == [1000, 5000]
    low, high = (row["max_frequency_hz"] for row in data["limits"])
    assert low > high > 0


def test_check_json_contract_and_exit_status():
    ok = run("check", str(THESIS / "loading-3kn-5hz.yaml"), "--json")
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["feasible"] is True
    bad = run("check", str(THESIS / "loading-10kn-1hz.yaml"), "--json")
    assert bad.returncode == 1
    data = json.loads(bad.stdout)
    assert data["feasible"] is False and data["min_margin"] < 0
    v = data["violations"][0]
    assert set(v) >= {"start_s", "end_s", "worst_force_n", "required_speed_mm_s", "limit_speed_mm_s"}
    assert abs(v["required_speed_mm_s"]) > abs(v["limit_speed_mm_s"])


def test_margin_fraction_is_reported():
    out = run("check", str(THESIS / "loading-3kn-5hz.yaml"), "--margin-fraction", "0.99", "--json")
    assert out.returncode == 1
    assert json.loads(out.stdout)["margin_fraction"] == 0.99


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (("analyze", "--set", "cylinder.rod_diameter_mm=70"), "rod_diameter_mm (70) must be smaller"),
        (("analyze", "--set", "valve.rated_flow_l_min=-1"), "valve.rated_flow_l_min"),
        (("analyze", "--set", "garbage"), "expected section.key=value"),
        (("analyze", "--bench", "/nonexistent/bench.yaml"), "cannot read bench file"),
        (("analyze", "--bench", str(BENCHES / "metu-2014-free-piston.yaml")), "free piston"),
        (("limits", "--amplitudes-n", "ten"), "expected numbers"),
        (("limits", "--amplitudes-n", "1000", "--test-speed-mm-s", "nan"), "--test-speed-mm-s"),
        (("check", "/nonexistent/profile.yaml"), "profile.yaml"),
        (("check", str(THESIS / "open-loop-validation.yaml")), "open_loop"),
        (("check", str(THESIS / "loading-3kn-5hz.yaml"), "--margin-fraction", "2"), "margin fraction"),
        (("limits",), "--amplitudes-n"),
        (("frobnicate",), "invalid choice"),
    ],
)
def test_errors_are_one_line_with_status_2(args, fragment):
    out = run(*args)
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    assert out.stderr.count("\n") == 1, out.stderr
    assert fragment in out.stderr


def test_users_create_applies_the_apis_rules_in_one_line(tmp_path):
    base = ("users", "create", "--role", "operator", "--database-url", f"sqlite:///{tmp_path / 'loadsim.db'}", "--data-dir", str(tmp_path))
    made = run(*base, "--username", "Ann.Smith", "--password", "correct horse battery", "--json")
    assert made.returncode == 0, made.stderr
    assert json.loads(made.stdout) == {"username": "ann.smith", "role": "operator"}
    for username, password, message in (
        ("ANN.SMITH", "correct horse battery", "loadsim users: user ann.smith exists"),
        ("ann smith", "correct horse battery", "loadsim users: --username: only letters, digits and _ . @ -"),
        ("bob", "too short", "loadsim users: --password: at least 12 characters"),
        ("bob", "qwertyuiop123", "loadsim users: --password: one of the most common passwords; choose another"),
        ("roberta", "roberta-rules-ok", "loadsim users: --password: must not contain the username"),
    ):
        out = run(*base, "--username", username, "--password", password)
        assert (out.returncode, out.stdout, out.stderr) == (2, "", message + "\n")


def test_a_reader_that_stops_early_gets_no_traceback():
    """`loadsim limits ... --json | head -c 20`: the pipe closes long before the 170 kB are written."""
    amplitudes = ",".join(str(100 + i) for i in range(2000))
    done = subprocess.run(
        f"{shlex.quote(sys.executable)} -m loadsim.cli.main limits --amplitudes-n {amplitudes} --json | head -c 20",
        shell=True, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.stdout.startswith("{") and len(done.stdout) == 20
    assert "Traceback" not in done.stderr and "BrokenPipe" not in done.stderr, done.stderr

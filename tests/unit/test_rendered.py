"""analysis/rendered.py: the rendered impedance of a virtual load, its dual-ten band, and the
margins of the loop it closes through the compliant test article (the shipped bench)."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from loadsim.analysis.metrics import virtual_load_metrics
from loadsim.analysis.predict import predict
from loadsim.analysis.rendered import (
    MIN_GAIN_MARGIN_DB,
    LoadLaw,
    kalman_steady_gain,
    load_analysis,
    rendered_dual_ten_hz,
    rendered_impedance,
    virtual_load_margins,
)
from loadsim.errors import ConfigError
from loadsim.physics.bench import load_bench
from loadsim.profiles import load_profile
from tests.conftest import BENCHES, REPO

HIL = REPO / "profiles" / "hil"

#: A bench near the ideal limit: a 10 kHz loop, a fast valve and stiff oil, a fast estimator.
IDEAL = [
    "controller.period_s=0.00025",
    "valve.bandwidth_hz=2000",
    "valve.rated_flow_l_min=250",
    "fluid.bulk_modulus_mpa=20000",
    "controller.kalman.process_intensity_mm2_per_s5=1e12",
]


def test_kalman_steady_gain_is_the_thesis_filter():
    """domain.md: the steady-state gain is about [0.419, 113 1/s, 1.52e4 1/s^2]."""
    bench = load_bench(BENCHES / "metu-2014.yaml")
    assert kalman_steady_gain(bench) == pytest.approx([0.419, 113, 1.52e4], rel=0.01)


def test_an_ideal_bench_renders_the_commanded_impedance():
    nominal = load_bench(BENCHES / "metu-2014.yaml")
    ideal = load_bench(BENCHES / "metu-2014.yaml", IDEAL)
    freq_hz = np.array([1.0, 5.0, 10.0])
    ratio = rendered_impedance(ideal, LoadLaw(300, 2, 5), freq_hz).ratio
    assert np.abs(ratio) == pytest.approx(1.0, abs=0.005)
    assert np.all(np.abs(np.degrees(np.angle(ratio))) < 0.5)
    assert np.abs(rendered_impedance(nominal, LoadLaw(300, 2, 5), freq_hz).ratio[-1] - 1) > 0.1  # the real bench does not
    assert rendered_dual_ten_hz(ideal, LoadLaw(300, 2, 5)).combined_hz > 4 * rendered_dual_ten_hz(nominal, LoadLaw(300, 2, 5)).combined_hz


def test_commanded_impedance_and_static_stiffness():
    bench = load_bench(BENCHES / "metu-2014.yaml")
    impedance = rendered_impedance(bench, LoadLaw(300, 2, 5), [0.01, 10.0])
    w = 2 * np.pi * 10.0
    assert impedance.commanded_n_per_mm[1] == pytest.approx(300 + 2j * w - 5e-3 * w**2)
    assert impedance.rendered_n_per_mm[0] == pytest.approx(300, rel=1e-3)  # the integrating loop holds k at rest


def test_todays_paths_reach_the_issues_simulated_band():
    """Issue 12: today's paths reach about 6.9 Hz (1 dB) and 9.8 Hz (10 deg) at 300 N/mm in simulation."""
    band = rendered_dual_ten_hz(load_bench(BENCHES / "metu-2014.yaml"), LoadLaw(300))
    assert band.gain_hz == pytest.approx(6.9, rel=0.1)
    assert band.phase_hz == pytest.approx(9.8, rel=0.1)
    assert band.combined_hz == band.gain_hz


@pytest.mark.parametrize(
    ("freq_hz", "name"),
    [(2.0, "spring-300n-per-mm-2hz"), (5.0, "spring-300n-per-mm-5hz"), (8.0, "spring-300n-per-mm-8hz-2p5mm")],
)
def test_the_linear_prediction_matches_the_shipped_springs_in_the_one_loop(freq_hz, name):
    """The shipped 300 N/mm springs predicted through the one control path (noise-free): their
    rendered stiffness and phase (first harmonics, the run metrics) as the analysis says."""
    bench = load_bench(BENCHES / "metu-2014.yaml").without_sensor_noise()
    profile = load_profile(HIL / f"{name}.yaml")
    metrics = virtual_load_metrics(predict(bench, profile), profile)
    predicted = rendered_impedance(bench, LoadLaw(300), [freq_hz]).rendered_n_per_mm[0]
    assert metrics["rendered_stiffness_n_per_mm"] == pytest.approx(abs(predicted), rel=0.015)
    assert metrics["rendered_phase_deg"] == pytest.approx(math.degrees(np.angle(predicted)), abs=1.0)


@pytest.mark.parametrize("load_aware_ff", [False, True])
def test_the_dual_ten_band_matches_the_shipped_sweep(load_aware_ff):
    """Issue 12's done-when: the shipped 2 mm test-article sweep from 0.5 to 15 Hz against a
    300 N/mm spring, with sensor noise; the band measured from its record within 10 % of the
    analysis's, also with the load-aware reference feedforward (set on the profile's load)."""
    bench = load_bench(BENCHES / "metu-2014.yaml")
    profile = load_profile(HIL / "sweep-2mm-0p5-15hz-spring-300n-per-mm.yaml")
    profile = profile.model_copy(update={"virtual_load": profile.virtual_load.model_copy(update={"load_aware_ff": load_aware_ff})})
    measured = virtual_load_metrics(predict(bench, profile), profile)
    predicted = rendered_dual_ten_hz(bench, LoadLaw(300, load_aware_ff=load_aware_ff))
    assert measured["rendered_dual_ten_gain_hz"] == pytest.approx(predicted.gain_hz, rel=0.1)
    assert measured["rendered_dual_ten_phase_hz"] == pytest.approx(predicted.phase_hz, rel=0.1)


def test_the_compensated_bench_inertia_widens_the_band_past_8_hz():
    """Issue 12's goal of a rendered dual-ten band of 8 Hz at 300 N/mm: the shipped sweep with
    12 kg of the bench's residual inertia cancelled, measured in the one control path, within
    10 % of the analysis; the band is judged against the spring alone."""
    bench = load_bench(BENCHES / "metu-2014.yaml")
    profile = load_profile(HIL / "sweep-2mm-0p5-15hz-spring-300n-per-mm-compensated.yaml")
    measured = virtual_load_metrics(predict(bench, profile), profile)
    predicted = rendered_dual_ten_hz(bench, LoadLaw(300, inertia_compensation_kg=12))
    assert min(measured["rendered_dual_ten_gain_hz"], measured["rendered_dual_ten_phase_hz"]) >= 8.0
    assert measured["rendered_dual_ten_gain_hz"] == pytest.approx(predicted.gain_hz, rel=0.1)
    assert measured["rendered_dual_ten_phase_hz"] == pytest.approx(predicted.phase_hz, rel=0.1)
    assert predicted.combined_hz > rendered_dual_ten_hz(bench, LoadLaw(300)).combined_hz + 1
    analysis = load_analysis(bench, profile.virtual_load)
    assert analysis.margins.accepted and analysis.band == predicted


def test_a_300_n_per_mm_spring_on_the_compliant_article_has_a_large_margin():
    verdict = virtual_load_margins(load_bench(BENCHES / "metu-2014.yaml"), LoadLaw(300))
    assert verdict.stable and verdict.accepted and verdict.reason == ""
    assert 25 < verdict.gain_margin_db < 45
    assert verdict.phase_margin_deg > 90
    assert verdict.static_loop_gain == pytest.approx(300 / 170)


def test_negative_stiffness_beyond_the_articles_is_refused_with_the_margin_named():
    bench = load_bench(BENCHES / "metu-2014.yaml")
    verdict = virtual_load_margins(bench, LoadLaw(-250))
    assert not verdict.stable and not verdict.accepted
    gain = next(s for s in verdict.shortfalls if s.name == "gain_margin_db")
    assert gain.value == pytest.approx(20 * math.log10(170 / 250), abs=0.01)  # the static loop gain k/k_article
    assert gain.by == pytest.approx(MIN_GAIN_MARGIN_DB - gain.value)
    assert "gain_margin_db" in verdict.reason and "unstable" in verdict.reason
    # within the article's stiffness it is stable, yet short of 6 dB until |k| < k_article / 2
    mild = virtual_load_margins(bench, LoadLaw(-100))
    assert mild.stable and [s.name for s in mild.shortfalls] == ["gain_margin_db"]
    assert virtual_load_margins(bench, LoadLaw(-60)).accepted


def test_a_delay_of_the_loads_path_lowers_the_phase_margin_by_w_t():
    bench = load_bench(BENCHES / "metu-2014.yaml")
    prompt = virtual_load_margins(bench, LoadLaw(3000))
    late = virtual_load_margins(bench, LoadLaw(3000, load_delay_s=0.002))
    assert late.gain_crossover_hz == pytest.approx(prompt.gain_crossover_hz)
    w_t_deg = math.degrees(2 * math.pi * prompt.gain_crossover_hz * 0.002)
    assert prompt.phase_margin_deg - late.phase_margin_deg == pytest.approx(w_t_deg, abs=0.01)


def test_a_stiff_spring_with_an_added_io_delay_is_refused():
    prompt = virtual_load_margins(load_bench(BENCHES / "metu-2014.yaml"), LoadLaw(3000))
    assert prompt.accepted
    delayed_bench = load_bench(BENCHES / "metu-2014.yaml", ["io.command_delay_ticks=2", "io.measurement_delay_ticks=1"])
    delayed = virtual_load_margins(delayed_bench, LoadLaw(3000))
    assert not delayed.accepted and {s.name for s in delayed.shortfalls} >= {"gain_margin_db", "phase_margin_deg"}
    # the bench's delay sits in the force loop too, so the crossover moves: the loss is near, not at, w T
    w_t_deg = math.degrees(2 * math.pi * prompt.gain_crossover_hz * delayed_bench.io_delay_s)
    assert prompt.phase_margin_deg - delayed.phase_margin_deg == pytest.approx(w_t_deg, rel=0.5)


def test_virtual_mass_large_enough_is_refused():
    bench = load_bench(BENCHES / "metu-2014.yaml")
    assert virtual_load_margins(bench, LoadLaw(0, 0, 5)).accepted
    assert virtual_load_margins(bench, LoadLaw(0, 0, 100)).accepted
    heavy = virtual_load_margins(bench, LoadLaw(0, 0, 200))  # still stable, too little margin
    assert heavy.stable and not heavy.accepted and heavy.shortfalls[0].name == "gain_margin_db"
    assert heavy.gain_crossover_hz > 10  # the mass loop's gain grows with frequency
    assert not virtual_load_margins(bench, LoadLaw(0, 0, 400)).stable


def test_bad_inputs_are_config_errors():
    bench = load_bench(BENCHES / "metu-2014.yaml")
    with pytest.raises(ConfigError, match="stiffness_n_per_mm"):
        virtual_load_margins(bench, LoadLaw(math.nan))
    with pytest.raises(ConfigError, match="zero"):
        rendered_dual_ten_hz(bench, LoadLaw(0))
    with pytest.raises(ConfigError, match="rigid"):
        virtual_load_margins(load_bench(BENCHES / "metu-2014.yaml", ["test_article.model=rigid"]), LoadLaw(300))
    with pytest.raises(ConfigError, match="load_delay_s"):
        virtual_load_margins(bench, LoadLaw(300, load_delay_s=-1))


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "loadsim.cli.main", "analyze", *args], capture_output=True, text=True, timeout=120)


def test_cli_json_keys_of_the_shipped_spring():
    out = _cli("--virtual-load", str(HIL / "spring-300n-per-mm-2hz.yaml"), "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert set(data["rendered_dual_ten_hz"]) == {"gain_hz", "phase_hz", "combined_hz"}
    assert data["rendered_dual_ten_hz"]["gain_hz"] == pytest.approx(7.07, abs=0.05)
    assert data["virtual_load_stable"] is True and data["virtual_load_margins"]["accepted"] is True
    assert set(data["virtual_load_margins"]) >= {"gain_margin_db", "phase_margin_deg", "accepted", "reason", "shortfalls"}
    assert data["virtual_load"]["stiffness_n_per_mm"] == 300 and data["virtual_load"]["load_aware_ff"] is False
    assert "extension" in data  # the bench's own figures stay


def test_cli_a_table_steeper_than_the_article_is_refused_and_bad_arguments(tmp_path):
    table = yaml.safe_load((HIL / "hinge-table-manoeuvre.yaml").read_text(encoding="utf-8"))
    shipped = json.loads(_cli("--virtual-load", str(HIL / "hinge-table-manoeuvre.yaml"), "--json").stdout)
    assert shipped["virtual_load_margins"]["accepted"] is True  # its negative slope stays well inside the article's stiffness
    load = table["virtual_load"]
    load["force_n"] = [[-300.0 * x for x in load["position_mm"]] for _ in load["force_n"]]  # -300 N/mm: beyond the article's 170
    steep = tmp_path / "steep.yaml"
    steep.write_text(yaml.safe_dump(table), encoding="utf-8")
    refused = json.loads(_cli("--virtual-load", str(steep), "--json").stdout)
    assert refused["virtual_load_stable"] is False
    assert refused["virtual_load_margins"]["shortfalls"][0]["name"] == "gain_margin_db"
    plain = tmp_path / "plain.yaml"
    plain.write_text(yaml.safe_dump({k: v for k, v in table.items() if k != "virtual_load"}), encoding="utf-8")
    for args, fragment in [
        (("--virtual-load", str(plain)), "plain.yaml: the profile has no virtual_load section"),
        (("--load-aware-ff",), "--load-aware-ff goes with --virtual-load PROFILE"),
        (("--virtual-load", str(tmp_path / "none.yaml")), "none.yaml"),
    ]:
        out = _cli(*args)
        assert out.returncode == 2, out.stderr
        assert fragment in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_the_analysis_before_a_run_reads_the_flag_from_the_load():
    """load_analysis (the check, the run's start, analyze) with the load's load_aware_ff:
    at 3000 N/mm it costs the margin that refuses the load (13.0 dB without it, 5.8 with it)."""
    bench = load_bench(BENCHES / "metu-2014.yaml")
    plain = _spring(3000).virtual_load
    aware = plain.model_copy(update={"load_aware_ff": True})
    (verdict, band), (aware_verdict, aware_band) = ((a.margins, a.band) for a in (load_analysis(bench, plain), load_analysis(bench, aware)))
    assert verdict.accepted and verdict == virtual_load_margins(bench, LoadLaw(3000))
    assert not aware_verdict.accepted and aware_verdict == virtual_load_margins(bench, LoadLaw(3000, load_aware_ff=True))
    assert aware_verdict.shortfalls[0].name == "gain_margin_db"
    assert (band, aware_band) == (
        rendered_dual_ten_hz(bench, LoadLaw(3000)),
        rendered_dual_ten_hz(bench, LoadLaw(3000, load_aware_ff=True)),
    )


def test_cli_load_aware_ff_is_the_profiles_flag(tmp_path):
    """`analyze --virtual-load P --load-aware-ff` gives what the profile's own load_aware_ff: true gives."""
    data = yaml.safe_load((HIL / "spring-300n-per-mm-2hz.yaml").read_text(encoding="utf-8"))
    data["virtual_load"]["load_aware_ff"] = True
    flagged = tmp_path / "aware.yaml"
    flagged.write_text(yaml.safe_dump(data), encoding="utf-8")
    by_option = json.loads(_cli("--virtual-load", str(HIL / "spring-300n-per-mm-2hz.yaml"), "--load-aware-ff", "--json").stdout)
    by_profile = json.loads(_cli("--virtual-load", str(flagged), "--json").stdout)
    for data in (by_option, by_profile):
        assert data["virtual_load"]["load_aware_ff"] is True
        assert data["rendered_dual_ten_hz"]["phase_hz"] == pytest.approx(11.06, abs=0.05)
    assert by_option["virtual_load_margins"] == by_profile["virtual_load_margins"]


def test_paths_default_to_the_benchs_controller_section():
    off = load_bench(BENCHES / "metu-2014.yaml", ["controller.reference_ff.enabled=false"])
    assert rendered_dual_ten_hz(off, LoadLaw(300)) == rendered_dual_ten_hz(
        load_bench(BENCHES / "metu-2014.yaml"), LoadLaw(300, reference_ff=False)
    )
    assert rendered_dual_ten_hz(off, LoadLaw(300, reference_ff=True)).phase_hz == pytest.approx(9.72, abs=0.01)


def _spring(k: float):
    base = load_profile(HIL / "spring-300n-per-mm-2hz.yaml")
    return base.model_copy(update={"virtual_load": base.virtual_load.model_copy(update={"stiffness_n_per_mm": k})})


def test_refused_loads_forced_through_in_simulation_diverge_or_oscillate():
    """The refusals are right: a spring softer than minus the article's stiffness runs the force
    to its clamp (a static divergence), a stiff spring through 3 + 3 ticks of I/O delay
    oscillates; the same loads accepted (no delay, or positive) stay bounded and smooth."""
    bench = load_bench(BENCHES / "metu-2014.yaml").without_sensor_noise()
    delayed = load_bench(BENCHES / "metu-2014.yaml", ["io.command_delay_ticks=3", "io.measurement_delay_ticks=3"]).without_sensor_noise()

    def forced(on, k):
        profile = _spring(k)
        verdict = load_analysis(on, profile.virtual_load).margins
        record = predict(on, profile)
        force = record.channel("force_n")
        middle = force[force.size // 4 : 3 * force.size // 4]
        return verdict, float(np.abs(force).max()), float(np.std(np.diff(middle))), profile.virtual_load.max_force_n

    verdict, peak, _, clamp = forced(bench, -400)
    assert not verdict.accepted and peak >= 0.99 * clamp  # runs to the clamp
    verdict, peak, _, clamp = forced(bench, 300)
    assert verdict.accepted and peak < 0.3 * clamp
    verdict, _, smooth, _ = forced(bench, 3000)
    assert verdict.accepted
    verdict, _, rough, _ = forced(delayed, 3000)
    assert not verdict.accepted and not verdict.stable
    assert rough > 5 * smooth  # a tick-to-tick oscillation of the force


def test_one_analysis_serves_the_check_its_bode_plot_and_the_runs_start(monkeypatch):
    """The check (margins, band, Bode plot) and the run's start (with the run's controller
    settings, unchanged) build the load's loop once; another bench's controller is analysed anew."""
    from loadsim.analysis import rendered
    from loadsim.runtime.runspec import controller_settings
    from loadsim.server.profiles import feasibility
    from loadsim.server.runs import refuse_unstable_load

    built = []
    original = rendered._LoadLoop

    class Counted(original):
        def __init__(self, bench, law):
            built.append(law)
            super().__init__(bench, law)

    monkeypatch.setattr(rendered, "_LoadLoop", Counted)
    bench = load_bench(BENCHES / "metu-2014.yaml")
    profile = _spring(301.25)  # a law no other test analyses
    checked = feasibility(bench, profile, 0.0)["virtual_load"]
    refuse_unstable_load(bench.model_copy(update={"controller": controller_settings(bench, {})}), profile.virtual_load)
    assert built == [LoadLaw(301.25)]
    analysis = load_analysis(bench, profile.virtual_load)
    assert analysis.margins == virtual_load_margins(bench, LoadLaw(301.25)) and analysis.band == rendered_dual_ten_hz(
        bench, LoadLaw(301.25)
    )
    assert checked["rendered_dual_ten_hz"] == analysis.band.as_dict() and checked["bode"]["stiffness_n_per_mm"] == 301.25
    built.clear()
    softer = controller_settings(bench, {"disturbance_ff": {"enabled": False}})
    assert load_analysis(bench.model_copy(update={"controller": softer}), profile.virtual_load) != analysis
    assert len(built) == 1


def test_the_analysis_cache_is_bounded(monkeypatch):
    from loadsim.analysis import rendered

    monkeypatch.setattr(rendered, "ANALYSIS_CACHE_SIZE", 2)
    bench = load_bench(BENCHES / "metu-2014.yaml")
    first = load_analysis(bench, _spring(302.5).virtual_load)
    for k in (303.5, 304.5):
        load_analysis(bench, _spring(k).virtual_load)
    assert len(rendered._CACHE) == 2
    assert load_analysis(bench, _spring(302.5).virtual_load) is not first  # evicted, analysed again
    assert load_analysis(bench, _spring(302.5).virtual_load) is load_analysis(bench, _spring(302.5).virtual_load)

"""The run report's Compensator section, from records of the one control path on the thesis bench
with sensor noise: which compensator ran, the target against the drive, the per-cycle errors on the
noise-free force (amplitude-phase control's first harmonic falls from the uncompensated 17 % to
at most 1 %; peak-valley control's peaks and valleys reach 1 %), the drive's own saturation check,
and a run without a compensator has no section."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from sqlalchemy.orm import Session

from loadsim.analysis.predict import predict
from loadsim.channels import SIGNALS
from loadsim.physics.bench import load_bench
from loadsim.profiles import Profile
from loadsim.reports import run_sections
from loadsim.reports.compensator import compensator_section, online_compensator
from loadsim.storage.models import Run
from loadsim.storage.traces import decimate
from tests.unit.test_exports import _store

SINE_10HZ = {
    "name": "report apc 10 Hz",
    "fade_in_s": 0.2,
    "reference": [{"type": "sine", "duration_s": 3.0, "amplitude": 1500.0, "freq_hz": 10.0}],
}
CYCLIC_2HZ = {
    "name": "report pvc 2 Hz",
    "reference": [
        {"type": "ramp", "duration_s": 0.5, "to": 1000.0},
        {"type": "sine", "duration_s": 6.0, "amplitude": 3000.0, "freq_hz": 2.0, "offset": 1000.0},
    ],
}


def _recorded(profile: dict, **controller):
    """(bench with the settings, profile, record, a transient run of it)."""
    base = load_bench()
    sections = {key: getattr(base.controller, key).model_copy(update=value) for key, value in controller.items()}
    bench = base.model_copy(update={"controller": base.controller.model_copy(update=sections)})
    parsed = Profile.model_validate(profile)
    record = predict(bench, parsed)
    run = Run(
        id=f"run-{profile['name'].replace(' ', '-')}",
        controller=bench.controller.model_dump(mode="json"),
        settings_history=[],
        period_s=bench.controller.period_s,
    )
    return bench, parsed, record, run


def _section(bench, profile, record, run):
    ticks = np.arange(record.samples.shape[0])
    shown = decimate(ticks, record.samples, run.period_s, SIGNALS, 2000)
    return compensator_section(run, profile, bench, record.samples, shown.time_s, shown.channels, 2)


def _figure(html: str, figure_id: str) -> dict:
    match = re.search(rf'data-figure-for="{re.escape(figure_id)}">(.*?)</script>', html, re.S)
    assert match, f"no figure {figure_id}"
    return json.loads(match.group(1))


@pytest.fixture(scope="module")
def apc_run():
    return _recorded(SINE_10HZ, amplitude_phase_control={"enabled": True, "max_gain": 1.5})


def test_apc_section_shows_the_first_harmonic_error_falling_to_1_percent(apc_run):
    bench, profile, record, run = apc_run
    assert online_compensator(run) == "amplitude_phase_control"
    section = _section(bench, profile, record, run)
    assert section.title == "Compensator"
    assert "amplitude-phase control" in section.html and "force_true_n" in section.html
    cycles = _figure(section.html, f"{run.id}-compensator-cycles")["data"]
    (errors,) = [trace["y"] for trace in cycles]
    assert len(errors) == 30  # 3 s of 10 Hz, a cycle each
    assert max(errors[-5:]) <= 1.0, errors
    drive = {trace["meta"]: trace for trace in _figure(section.html, f"{run.id}-compensator-drive")["data"]}
    assert set(drive) == {"force_ref_n", "drive_n", "force_true_n"}
    assert max(abs(d - t) for d, t in zip(drive["drive_n"]["y"], drive["force_ref_n"]["y"], strict=True)) > 150.0
    assert "The drive&#x27;s own saturation check" in section.html or "The drive's own saturation check" in section.html


def test_the_same_figures_of_an_uncompensated_run_stay_near_17_percent(apc_run):
    """The comparison that makes the previous test able to fail: the per-cycle figure of the same
    sine without APC, computed the same way, when the history shows it switched on only at the end."""
    bench, profile, record, _ = _recorded(SINE_10HZ)
    run = Run(id="run-uncompensated", controller=bench.controller.model_dump(mode="json"), period_s=bench.controller.period_s,
              settings_history=[{"time_s": 3.1, "user": "olga", "change": {"amplitude_phase_control": {"enabled": True}}}])  # fmt: skip
    assert online_compensator(run) == "amplitude_phase_control"
    section = _section(bench, profile, record, run)
    assert "on at 3.1 s" in section.html
    (errors,) = [trace["y"] for trace in _figure(section.html, f"{run.id}-compensator-cycles")["data"]]
    assert min(errors[-5:]) > 15.0, errors


def test_pvc_section_shows_peaks_and_valleys_within_1_percent():
    bench, profile, record, run = _recorded(CYCLIC_2HZ, peak_valley_control={"enabled": True})
    section = _section(bench, profile, record, run)
    assert "peak-valley control" in section.html
    peak, valley = _figure(section.html, f"{run.id}-compensator-cycles")["data"]
    assert (peak["meta"], valley["meta"]) == ("peak_error_pct", "valley_error_pct") and len(peak["y"]) == 12
    assert abs(peak["y"][-1]) <= 1.0 and abs(valley["y"][-1]) <= 1.0, (peak["y"], valley["y"])
    assert max(abs(p) for p in peak["y"][:1]) > abs(peak["y"][-1])


def test_a_real_bench_record_is_judged_on_the_measured_force(apc_run):
    bench, profile, record, run = apc_run
    samples = record.samples.copy()
    samples[:, SIGNALS.index("force_true_n")] = np.nan  # a real bench has no truth
    record = type(record)(record.period_s, samples, record.first_tick)
    section = _section(bench, profile, record, run)
    drive = {trace["meta"] for trace in _figure(section.html, f"{run.id}-compensator-drive")["data"]}
    assert "force_n" in drive and "force_true_n" not in drive


def test_the_runs_own_compensator_record_names_it_and_is_shown(apc_run):
    bench, profile, record, _ = apc_run
    run = Run(
        id="run-recorded", controller=bench.controller.model_dump(mode="json"), period_s=bench.controller.period_s, settings_history=[]
    )
    run.compensator = {"method": "pvc", "final": {"amplitude_correction": 0.01}}  # as a run that records its compensator has it
    assert online_compensator(run) == "peak_valley_control"
    section = _section(bench, profile, record, run)
    assert "amplitude_correction" in section.html and "The run&#x27;s compensator record" in section.html


def test_a_run_without_a_compensator_has_no_section():
    bench, profile, record, run = _recorded(SINE_10HZ)
    assert online_compensator(run) is None
    assert _section(bench, profile, record, run) is None
    run.compensator = {"method": "none"}  # a record that says none ran
    assert _section(bench, profile, record, run) is None


def test_a_run_that_played_a_drive_has_the_section_without_online_figures():
    bench, profile, record, run = _recorded(SINE_10HZ)
    run.compensator = {"method": "drive", "drive_id": 7}
    section = _section(bench, profile, record, run)
    assert "a stored drive (drive iteration)" in section.html and "drive_id" in section.html
    assert "Error per cycle" not in section.html and "saturation check" in section.html


def test_a_run_ended_early_has_the_cycles_it_ran_and_no_saturation_check(apc_run):
    bench, profile, record, run = apc_run
    early = type(record)(record.period_s, record.samples[:1500], record.first_tick)
    section = _section(bench, profile, early, run)
    (errors,) = [trace["y"] for trace in _figure(section.html, f"{run.id}-compensator-cycles")["data"]]
    assert len(errors) == 15 and "saturation check" not in section.html  # 1.5 s of the sine (its fade-in is part of it)


def test_a_stored_runs_report_places_the_section_before_the_plots(migrated_engine, apc_run):
    bench, _, record, _ = apc_run
    stored = _store(migrated_engine, bench, record.samples, name="apc", run_id="run-apc", profile=SINE_10HZ)
    with Session(migrated_engine) as session:
        titles = [fragment.title for fragment in run_sections(session, session.get(Run, stored.id))]
    assert titles.index("Bench and controller") < titles.index("Compensator") < titles.index("Force tracking")

"""The metrics the recorder stores for a run, on the record a swept profile is predicted to give."""

from __future__ import annotations

from loadsim.analysis.predict import predict
from loadsim.api.recorder import run_record_metrics
from loadsim.physics.bench import load_bench
from loadsim.profiles import Profile
from loadsim.storage.models import Run
from tests.api.live import CHIRP_5S


def test_the_response_is_given_at_the_frequencies_asked_for_and_one_outside_the_sweep_costs_only_the_response():
    bench, profile = load_bench(), Profile.model_validate(CHIRP_5S)
    run = Run(
        profile_snapshot=profile.model_dump(mode="json"), bench_snapshot=bench.model_dump(mode="json"), period_s=bench.controller.period_s
    )
    record = predict(bench, profile)
    plain = run_record_metrics(run, record)
    assert "gain_db_at_hz" not in plain and plain["dual_ten_bandwidth_hz"] > 0
    asked = run_record_metrics(run, record, (2.5, 5.0))
    assert set(asked["gain_db_at_hz"]) == set(asked["phase_deg_at_hz"]) == {"2.5", "5"}
    assert {k: v for k, v in asked.items() if not k.endswith("_at_hz")} == plain
    assert run_record_metrics(run, record, (5.0, 40.0)) == plain  # 40 Hz is above the sweep: the dual-ten stands

"""The unload of a virtual-load run follows the test article: the force loop holds zero force
while something else moves the article, until it stops, the operator closes the valve, or the
maximum time has passed; a force-profile run keeps the standard unload."""

import numpy as np
import pytest
from pydantic import ValidationError

from loadsim.analysis.predict import predict
from loadsim.bench.simulated import SimulatedBench
from loadsim.physics.bench import Interlocks, load_bench
from loadsim.profiles import Profile, load_profile
from loadsim.runtime.external_load import open_external
from loadsim.runtime.journal import read_journal
from loadsim.runtime.worker import CommandError, Worker
from tests.conftest import BENCHES, REPO
from tests.virtual_loads import fmu_profile

SPRING_2HZ = REPO / "profiles" / "hil" / "spring-300n-per-mm-2hz.yaml"
ABORT_TICK = 3125  # 3.125 s into the 10 s sine: the article mid-stroke at speed


@pytest.fixture(scope="module")
def stiff_bench():
    """The shipped bench against an active (position-servo) test article: it barely yields,
    as a flight actuator would not."""
    return load_bench(BENCHES / "metu-2014.yaml", ["test_article.model=active"])


def _aborted(bench, tmp_path, limits: dict | None = None, ticks_after: int = 30_000, operator_valve_off_after: int | None = None):
    """A 300 N/mm spring run aborted mid-sine; its record, its worker and the index of the abort."""
    if limits:
        bench = bench.model_copy(update={"interlocks": bench.interlocks.model_copy(update=limits)})
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    profile = load_profile(SPRING_2HZ)
    run_id = worker.command("start", {"run": {"profile": profile.model_dump(mode="json")}})["run_id"]
    for _ in range(ABORT_TICK):
        worker.tick()
    worker.command("abort")
    for n in range(ticks_after):
        if worker.run is None:
            break
        if n == operator_valve_off_after:
            assert worker.command("valve_off") == {"state": "idle"}
            assert not worker.status().valve_enabled
            break
        worker.tick()
    record = read_journal(tmp_path / f"{run_id}.journal").record(bench.controller.period_s)
    return record, worker


def _unload_events(worker):
    return [e for e in worker.last_run["events"] if e["kind"] == "unload"]


def test_an_aborted_virtual_load_run_holds_zero_force_while_the_article_moves_on(stiff_bench, tmp_path):
    record, worker = _aborted(stiff_bench, tmp_path)
    force, reference, setpoint = record.channel("force_n"), record.channel("force_ref_n"), record.channel("test_setpoint_mm")
    after_ramp = slice(_ramp_end(record, stiff_bench), None)
    assert abs(reference[ABORT_TICK]) > 300  # the load was pushing when the abort came
    assert not reference[after_ramp].any() and not record.channel("virtual_load_n")[ABORT_TICK + 1 :].any()
    assert np.ptp(setpoint[after_ramp]) > 8  # the article went on along its sine through the unload ...
    assert np.abs(force[after_ramp]).max() < 300  # ... and the loop held the force near zero
    assert len(record) > 9000  # until the sine had faded out: the article stopped
    assert worker.last_run["end_state"] == "aborted"
    (event,) = _unload_events(worker)
    assert event["ended"] == "article_stopped" and "stopped" in event["message"]
    assert not worker.status().valve_enabled and worker.state == "idle"


def _without_following(bench):
    """``unload_follow_max_s`` 0: the valve is nulled when the ramp ends, the old unload."""
    return bench.model_copy(update={"interlocks": bench.interlocks.model_copy(update={"unload_follow_max_s": 0.0})})


def _ramp_end(record, bench) -> int:
    """The first row after an unload's ramp from the abort."""
    ramp_s = abs(record.channel("force_ref_n")[ABORT_TICK]) / bench.interlocks.unload_rate_n_per_s
    return ABORT_TICK + int(np.ceil(ramp_s / record.period_s)) + 1


@pytest.mark.parametrize("article", ["active", "compliant"])
def test_a_nulled_valve_would_lock_the_moving_article_into_kilonewtons_and_following_holds_it_near_zero(article):
    """Predicted, aborted mid-sine while the article moves on: the old unload (valve nulled after
    the ramp) lets the spring pack build kilonewtons, more against the stiff active article; the
    following unload keeps |force| small until the article has stopped, and after."""
    bench = load_bench(BENCHES / "metu-2014.yaml", [f"test_article.model={article}"])
    profile = load_profile(SPRING_2HZ)
    old = predict(_without_following(bench), profile, unload_at_s=ABORT_TICK * 0.001)
    new = predict(bench, profile, unload_at_s=ABORT_TICK * 0.001)
    assert old.meta["unload_ended"] == "timeout" and new.meta["unload_ended"] == "article_stopped"
    assert len(old) == len(new) == 10_001  # the whole sine: after the unload the valve is nulled, the article goes on
    after_old, after_new = np.abs(old.channel("force_n")[_ramp_end(old, bench) :]), np.abs(new.channel("force_n")[_ramp_end(new, bench) :])
    assert after_old.max() > {"active": 4000, "compliant": 1500}[article]
    assert after_new.max() < 300
    assert new.meta["unload_rows"] * new.period_s > 6.5  # it followed the article to the sine's fade-out


def test_a_following_unload_that_outlasts_its_maximum_nulls_the_valve_and_says_so(stiff_bench, tmp_path):
    record, worker = _aborted(stiff_bench, tmp_path, {"unload_follow_max_s": 0.5})
    ramp_s = abs(record.channel("force_ref_n")[ABORT_TICK]) / stiff_bench.interlocks.unload_rate_n_per_s
    assert (len(record) - ABORT_TICK) * record.period_s == pytest.approx(ramp_s + 0.5, abs=0.003)
    (event,) = _unload_events(worker)
    assert event["ended"] == "timeout" and "0.5 s after the unload's ramp" in event["message"]


def test_the_operator_closes_the_valve_of_a_following_unload_at_once(stiff_bench, tmp_path):
    record, worker = _aborted(stiff_bench, tmp_path, operator_valve_off_after=500)
    assert len(record) == ABORT_TICK + 500  # not a row after the command
    assert worker.last_run["end_state"] == "aborted"
    (event,) = _unload_events(worker)
    assert event["ended"] == "valve_closed"
    with pytest.raises(CommandError, match="already closed"):
        worker.command("valve_off")


def test_the_operator_valve_off_of_a_running_run_aborts_it_with_the_valve_closed(stiff_bench, tmp_path):
    worker = Worker(stiff_bench, SimulatedBench(stiff_bench), tmp_path)
    worker.connect()
    worker.command("start", {"run": {"profile": load_profile(SPRING_2HZ).model_dump(mode="json")}})
    for _ in range(100):
        worker.tick()
    assert worker.command("valve_off") == {"state": "idle"}
    assert worker.run is None and worker.last_run["end_state"] == "aborted" and not worker.status().valve_enabled


@pytest.mark.parametrize(
    ("at_tick", "overrides"), [(ABORT_TICK, []), (None, []), (ABORT_TICK, ["io.command_delay_ticks=1", "io.measurement_delay_ticks=2"])]
)
def test_the_predicted_unload_equals_the_worker_record(tmp_path, at_tick, overrides):
    """One loop: a virtual-load run aborted mid-sine, or at its normal end, gives the prediction's
    rows sample for sample up to the unload's end, with the I/O delays too."""
    bench = load_bench(BENCHES / "metu-2014.yaml", ["test_article.model=active", *overrides])
    profile = load_profile(SPRING_2HZ)
    expected = predict(bench, profile, unload_at_s=1e9 if at_tick is None else at_tick * bench.controller.period_s)
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    run_id = worker.command("start", {"run": {"profile": profile.model_dump(mode="json")}})["run_id"]
    while worker.state == "running" and worker.run_rows != at_tick:
        worker.tick()
    if at_tick is not None:
        worker.command("abort")
    while worker.run is not None:
        worker.tick()
    record = read_journal(tmp_path / f"{run_id}.journal").record(bench.controller.period_s)
    assert len(record) == expected.meta["unload_from_row"] + expected.meta["unload_rows"]
    np.testing.assert_array_equal(record.samples, expected.samples[: len(record)])
    assert _unload_events(worker)[0]["ended"] == expected.meta["unload_ended"] == "article_stopped"


def test_the_predicted_unload_of_an_fmu_run_equals_the_worker_record(tmp_path, spring_fmu):
    """The same with an FMU load, evaluated in Python while the profile runs and not in its unload."""
    bench = load_bench(BENCHES / "metu-2014.yaml", ["test_article.model=active"])
    profile = Profile.model_validate(fmu_profile(spring_fmu, duration_s=3.0))
    external = open_external(profile.virtual_load, bench.controller.period_s)
    try:
        expected = predict(bench, profile, external, unload_at_s=1.625)
    finally:
        external.close()
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    run_id = worker.command("start", {"run": {"profile": profile.model_dump(mode="json")}})["run_id"]
    for _ in range(1625):
        worker.tick()
    worker.command("abort")
    while worker.run is not None:
        worker.tick()
    record = read_journal(tmp_path / f"{run_id}.journal").record(bench.controller.period_s)
    assert len(record) == expected.meta["unload_from_row"] + expected.meta["unload_rows"] > 2000
    np.testing.assert_array_equal(record.samples, expected.samples[: len(record)])
    assert not record.channel("virtual_load_input")[1625:].any()  # the FMU is not stepped in the unload


def test_a_force_profile_run_keeps_the_standard_unload(stiff_bench, tmp_path):
    """No virtual load: the article holds where it is and the unload ends on the force, no event."""
    profile = load_profile(SPRING_2HZ).model_copy(update={"virtual_load": None})
    worker = Worker(stiff_bench, SimulatedBench(stiff_bench), tmp_path)
    worker.connect()
    run_id = worker.command("start", {"run": {"profile": profile.model_dump(mode="json")}})["run_id"]
    for _ in range(ABORT_TICK):
        worker.tick()
    worker.command("abort")
    while worker.run is not None:
        worker.tick()
    record = read_journal(tmp_path / f"{run_id}.journal").record(stiff_bench.controller.period_s)
    assert (record.channel("test_setpoint_mm")[ABORT_TICK:] == record.channel("test_setpoint_mm")[ABORT_TICK]).all()
    assert len(record) - ABORT_TICK < 100 and _unload_events(worker) == []


@pytest.mark.parametrize(
    ("key", "value", "words"),
    [
        ("unload_follow_stop_mm_s", 0, "greater than 0"),
        ("unload_follow_hold_s", -1, "greater than 0"),
        ("unload_follow_max_s", -0.1, "greater than or equal to 0"),
        ("unload_follow_max_s", 601, "less than or equal to 600"),
    ],
)
def test_bad_follow_settings_name_the_field(key, value, words):
    with pytest.raises(ValidationError) as info:
        Interlocks.model_validate({key: value})
    (error,) = info.value.errors()
    assert error["loc"] == (key,) and words in error["msg"]

"""analysis/load_check.py: a virtual-load profile checked along the motion the article will have
under the load (the noise-free prediction), or along its load's motion envelope."""

import math

import numpy as np
import pytest
from pydantic import ValidationError

from loadsim.analysis.load_check import check_with_load, enveloped
from loadsim.analysis.predict import predict
from loadsim.controller.virtual_load import on_motion
from loadsim.physics.bench import load_bench
from loadsim.physics.saturation import check_locus, loaded_test_velocity_mm_s
from loadsim.profiles import HoldSegment, Profile, load_profile, sample_profile
from tests.conftest import BENCHES, REPO

SPRING_8HZ = REPO / "profiles" / "hil" / "spring-300n-per-mm-8hz-2p5mm.yaml"


def _amplitude(profile: Profile, amplitude_mm: float) -> Profile:
    return profile.model_copy(update={"test_article": [profile.test_article[0].model_copy(update={"amplitude": amplitude_mm})]})


def _moved_from_outside(profile: Profile, **envelope) -> Profile:
    """``profile`` with a resting set-point and its load's motion envelope ``envelope``."""
    data = profile.model_dump(mode="json")
    data["test_article"] = [HoldSegment(duration_s=profile.duration_s, value=0).model_dump(mode="json")]
    data["virtual_load"]["motion_envelope"] = envelope
    return Profile.model_validate(data)


def _along_setpoint(bench, profile: Profile):
    """The check as it was: the load on the planned set-point, the article's yield under that force."""
    period_s = bench.controller.period_s
    samples = sample_profile(profile, period_s)
    force_n = samples.reference + on_motion(profile.virtual_load, samples.test_position_mm, period_s)
    return check_locus(bench, samples.time_s, force_n, loaded_test_velocity_mm_s(bench, force_n, samples.test_position_mm, period_s))


@pytest.fixture(scope="module")
def bench():
    return load_bench(BENCHES / "metu-2014.yaml")


def test_5_mm_at_8_hz_saturates_the_valve_where_the_simulation_does(bench):
    """Issue 12: "5 mm at 8 Hz saturates the valve". The set-point check missed it (the load on
    the planned motion asks 300 N/mm; the bench renders about 254, so the piston travels more);
    along the loaded motion it is refused at the instants where the simulated valve saturates."""
    shipped = load_profile(SPRING_8HZ)
    assert check_with_load(bench, shipped).feasible and check_with_load(bench, shipped).min_margin > 0.4
    wide = _amplitude(shipped, 5.0)
    assert _along_setpoint(bench, wide).feasible  # what it was
    check = check_with_load(bench, wide)
    assert not check.feasible and check.min_margin < 0
    record = predict(bench.without_sensor_noise(), wide)
    saturated = np.abs(record.channel("command_v")) >= 0.999 * bench.valve.max_command_v
    first_s = record.channel("time_s")[saturated][0]
    assert check.violations[0].start_s == pytest.approx(first_s, abs=0.01)
    starts_s = np.array([v.start_s for v in check.violations])
    assert np.all(np.diff(starts_s) > 0.1 / 8) and len(starts_s) > 50  # twice a period (out and back), over the motion
    assert {v.direction for v in check.violations} <= {"extension", "retraction"}


def test_a_motion_from_outside_is_judged_by_the_loads_envelope(bench):
    shipped = load_profile(SPRING_8HZ)
    resting = _moved_from_outside(shipped, amplitude_mm=5.0, freq_hz=8.0)
    moved = enveloped(resting)
    assert moved.test_article[0].amplitude == 5.0 and moved.test_article[0].freq_hz == 8.0
    refused = check_with_load(bench, resting)
    assert not refused.feasible and refused.violations == check_with_load(bench, _amplitude(shipped, 5.0)).violations
    w = 2 * math.pi * 8.0  # 2.5 mm at 8 Hz as peak speed and acceleration
    peaks = _moved_from_outside(shipped, peak_speed_mm_s=2.5 * w, peak_accel_mm_s2=2.5 * w * w)
    assert peaks.virtual_load.motion_envelope.sine() == pytest.approx((2.5, 8.0))
    assert check_with_load(bench, peaks).min_margin == pytest.approx(check_with_load(bench, shipped).min_margin, abs=1e-3)
    assert _along_setpoint(bench, peaks).min_margin > 0.9  # the set-point rests


@pytest.mark.parametrize(
    ("envelope", "words"),
    [
        ({"amplitude_mm": 5.0}, "give amplitude_mm and freq_hz, or peak_speed_mm_s and peak_accel_mm_s2"),
        ({"amplitude_mm": 5.0, "freq_hz": 8.0, "peak_speed_mm_s": 10.0}, "give amplitude_mm and freq_hz"),
        ({"peak_speed_mm_s": 1.0, "peak_accel_mm_s2": 1e5}, "beyond"),  # 25 kHz
        ({"amplitude_mm": -1, "freq_hz": 8.0}, "greater than 0"),
    ],
)
def test_a_bad_envelope_names_the_field(envelope, words):
    data = load_profile(SPRING_8HZ).model_dump(mode="json")
    data["virtual_load"]["motion_envelope"] = envelope
    with pytest.raises(ValidationError) as info:
        Profile.model_validate(data)
    ((error),) = info.value.errors()
    assert error["loc"][:2] == ("virtual_load", "motion_envelope") and words in error["msg"], error

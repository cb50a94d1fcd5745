"""Tests of the profile schema: defaults, continuity of levels and refusals with field and reason."""

import json
import math

import numpy as np
import pytest
from pydantic import ValidationError

from loadsim.api.gate import MAX_BODY_BYTES
from loadsim.errors import describe_validation_error
from loadsim.profiles import (
    MAX_DESCRIPTION_CHARS,
    MAX_FORCE_N,
    MAX_LOOP_RATE_HZ,
    MAX_MULTISINE_COMPONENTS,
    MAX_PROFILE_COMPONENTS,
    MAX_SEGMENTS,
    MAX_TABLE_POINTS,
    ChirpSegment,
    HoldSegment,
    Profile,
    RampSegment,
    SineSegment,
    TableSegment,
    sample_profile,
    segment_end_values,
)
from loadsim.runtime.channel import MAX_LINE_BYTES
from loadsim.runtime.runspec import RunSpec


def _profile(**fields):
    return {"name": "test", "reference": [{"type": "hold", "duration_s": 10.0}], **fields}


def _sine(**fields):
    return {"type": "sine", "duration_s": 1, "amplitude": 1, "freq_hz": 1, **fields}


def _refusal(data) -> str:
    with pytest.raises(ValidationError) as caught:
        Profile.model_validate(data)
    return describe_validation_error(caught.value)


def test_defaults_and_duration():
    profile = Profile.model_validate(
        _profile(reference=[{"type": "step", "duration_s": 2, "value": 100}, {"type": "hold", "duration_s": 3.5}])
    )
    assert profile.mode == "force"
    assert profile.preload_n == 0 and profile.fade_in_s == 0 and profile.fade_out_s == 0
    assert profile.test_article == []
    assert profile.duration_s == pytest.approx(5.5)
    assert profile.reference_unit == "N"


def test_models_are_frozen():
    profile = Profile.model_validate(_profile())
    with pytest.raises(ValidationError):
        profile.preload_n = 1000.0


def test_table_duration_defaults_to_last_point():
    segment = TableSegment(points=[(0, 0), (1.5, 10)])
    assert segment.duration_s == 1.5
    assert TableSegment(points=[(0, 0), (1.5, 10)], duration_s=4).duration_s == 4


def test_dump_round_trip():
    profile = Profile.model_validate(
        _profile(
            reference=[{"type": "multisine", "duration_s": 1, "components": [{"amplitude": 5, "freq_hz": 2}]}],
            test_article=[{"type": "table", "points": [[0, 0], [1, 2]]}],
        )
    )
    assert Profile.model_validate(profile.model_dump()) == profile
    assert Profile.model_validate_json(profile.model_dump_json()) == profile


def test_segment_end_values_chain_previous_levels():
    segments = [
        RampSegment(duration_s=1, to=100),
        HoldSegment(duration_s=1),
        SineSegment(duration_s=1, amplitude=10, freq_hz=1.25),
        ChirpSegment(duration_s=2, amplitude=3, start_hz=1, end_hz=2, offset=-5),
    ]
    # sine: 100 + 10 sin(2 pi 1.25); chirp: phase 2 pi * T (f0 + f1) / 2 = 2 pi * 3 cycles -> sin = 0
    assert segment_end_values(segments) == pytest.approx([100, 100, 110, -5], abs=1e-9)


def test_logarithmic_chirp_end_value():
    segment = ChirpSegment(duration_s=2, amplitude=1, start_hz=1, end_hz=4, sweep="logarithmic")
    cycles = 2 * (4 - 1) / math.log(4)  # integral of f0 (f1/f0)^(t/T) over T
    assert segment.end_value(0.0) == pytest.approx(math.sin(2 * math.pi * cycles))


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (
            _profile(reference=[_sine(amplitude=math.nan)]),
            "reference.0.amplitude: Input should be a finite number",
        ),
        (
            _profile(reference=[{"type": "hold", "duration_s": -1}]),
            "reference.0.duration_s: Input should be greater than 0",
        ),
        (
            _profile(reference=[_sine(freq_hz=1e9)]),
            "reference.0.freq_hz: Input should be less than or equal to 200",
        ),
        (
            _profile(reference=[{"type": "chirp", "duration_s": 1, "amplitude": 1, "start_hz": 0, "end_hz": 5}]),
            "reference.0.start_hz: Input should be greater than 0",
        ),
        (
            _profile(reference=[{"type": "table", "points": [[t, 0] for t in range(MAX_TABLE_POINTS + 1)]}]),
            f"reference.0.points: List should have at most {MAX_TABLE_POINTS} items",
        ),
        (
            _profile(reference=[{"type": "hold", "duration_s": 0.001}] * (MAX_SEGMENTS + 1)),
            f"reference: List should have at most {MAX_SEGMENTS} items after validation, not {MAX_SEGMENTS + 1}",
        ),
        (
            _profile(test_article=[{"type": "hold", "duration_s": 0.01}] * (MAX_SEGMENTS + 1)),
            f"test_article: List should have at most {MAX_SEGMENTS} items after validation, not {MAX_SEGMENTS + 1}",
        ),
        (
            _profile(reference=[{"type": "table", "points": [[t / 100, 0] for t in range(MAX_TABLE_POINTS // 2 + 1)]}] * 2),
            f"reference: {2 * (MAX_TABLE_POINTS // 2 + 1)} table points in all exceed the {MAX_TABLE_POINTS} limit",
        ),
        (
            _profile(
                reference=[
                    {"type": "multisine", "duration_s": 1, "components": [{"amplitude": 1, "freq_hz": 1}] * MAX_MULTISINE_COMPONENTS}
                ]
                * (MAX_PROFILE_COMPONENTS // MAX_MULTISINE_COMPONENTS + 1)
            ),
            f"reference: {MAX_PROFILE_COMPONENTS + MAX_MULTISINE_COMPONENTS} multisine and random components in all exceed the "
            f"{MAX_PROFILE_COMPONENTS} limit",
        ),
        (
            _profile(description="x" * (MAX_DESCRIPTION_CHARS + 1)),
            f"description: String should have at most {MAX_DESCRIPTION_CHARS} characters",
        ),
        (
            _profile(name="bad\x00name"),
            "name: must not contain a NUL character (databases and HDF5 files cannot store it)",
        ),
        (
            _profile(description="\x00"),
            "description: must not contain a NUL character (databases and HDF5 files cannot store it)",
        ),
        (
            _profile(reference=[{"type": "hold", "duration_s": 1, "valu": 3}]),
            "reference.0.valu: Extra inputs are not permitted",
        ),
        (_profile(preload=5), "preload: Extra inputs are not permitted"),
        (
            _profile(reference=[{"type": "hold", "duration_s": 1}, _sine(amplitude=60000)]),
            "reference.1.amplitude: 60000 N exceeds the 50000 N limit",
        ),
        (
            _profile(preload_n=5000, reference=[_sine(amplitude=46000)]),
            "reference.0.amplitude: 51000 N (|amplitude| + |preload_n|) exceeds the 50000 N limit",
        ),
        (
            _profile(reference=[{"type": "step", "duration_s": 1, "value": 40000}, _sine(amplitude=20000)]),
            "reference.1.amplitude: 60000 N (|offset| + |amplitude|) exceeds the 50000 N limit",
        ),
        (
            _profile(
                reference=[
                    {
                        "type": "multisine",
                        "duration_s": 1,
                        "components": [{"amplitude": 30000, "freq_hz": 1}, {"amplitude": 30000, "freq_hz": 2}],
                    }
                ]
            ),
            "reference.0.components: 60000 N exceeds the 50000 N limit",
        ),
        (
            _profile(reference=[{"type": "table", "points": [[0, 0], [1, 2], [2, -70000]]}]),
            "reference.0.points.2: 70000 N exceeds the 50000 N limit",
        ),
        (
            _profile(mode="open_loop", reference=[_sine(amplitude=12)]),
            "reference.0.amplitude: 12 V exceeds the 10 V limit",
        ),
        (
            _profile(test_article=[{"type": "ramp", "duration_s": 10, "to": 600}]),
            "test_article.0.to: 600 mm exceeds the 500 mm limit",
        ),
        (
            _profile(test_article=[{"type": "hold", "duration_s": 9.5}]),
            "test_article: duration 9.5 s differs from the reference duration 10 s",
        ),
        (_profile(mode="open_loop", preload_n=500), "preload_n: must be 0 in open_loop mode, not 500 N"),
        (_profile(preload_n=MAX_FORCE_N * 2), "preload_n: Input should be less than or equal to 50000"),
        (
            _profile(reference=[{"type": "table", "points": [[0, 0], [2, 1], [2, 3]]}]),
            "reference.0.points: times must be strictly increasing: point 2 at 2 s is not after 2 s",
        ),
        (
            _profile(reference=[{"type": "table", "points": [[0.5, 0], [2, 1]]}]),
            "reference.0.points: the first point must be at 0 s, not 0.5 s",
        ),
        (
            _profile(reference=[{"type": "table", "points": [[0, 0], [2, 1]], "duration_s": 1}]),
            "reference.0.duration_s: 1 s is shorter than the last point's time 2 s",
        ),
        (
            _profile(reference=[{"type": "hold", "duration_s": 3000}, {"type": "hold", "duration_s": 3000}]),
            "reference: total duration 6000 s exceeds the 3600 s limit",
        ),
        (
            _profile(fade_in_s=6, fade_out_s=5),
            "fade_out_s: fade_in_s + fade_out_s = 11 s exceeds the profile duration 10 s",
        ),
        (_profile(fade_in_s=-1), "fade_in_s: Input should be greater than or equal to 0"),
        (_profile(reference=[]), "reference: List should have at least 1 item"),
        (_profile(reference=[{"type": "sinus", "duration_s": 1}]), "reference.0: Input tag 'sinus'"),
        (_profile(name=""), "name: String should have at least 1 character"),
    ],
)
def test_refusals_name_the_field_and_reason(data, expected):
    assert expected in _refusal(data)


def test_test_article_within_one_millisecond_is_accepted():
    profile = Profile.model_validate(_profile(test_article=[{"type": "hold", "duration_s": 10.0005}]))
    assert len(profile.test_article) == 1


def test_several_problems_are_reported_together():
    message = _refusal(
        _profile(
            mode="open_loop",
            preload_n=1,
            reference=[_sine(amplitude=11)],
        )
    )
    assert "preload_n:" in message and "reference.0.amplitude: 11 V" in message


def test_json_schema_is_available():
    schema = Profile.model_json_schema()
    assert set(schema["properties"]) >= {"name", "mode", "preload_n", "reference", "test_article"}


def test_a_60_s_drive_table_recorded_at_4_khz_is_accepted_and_fits_the_api_and_the_worker_channel():
    """A measured drive file of 60 s at the fastest loop rate (240 001 points) is a valid
    profile, samples to one value per 0.25 ms period, and as JSON fits the largest body the
    API takes for a run and the worker's command line."""
    period_s = 1 / MAX_LOOP_RATE_HZ
    n = 60 * MAX_LOOP_RATE_HZ + 1
    points = [
        [round(i * period_s, 5), round(3000.0 * math.sin(2 * math.pi * 5.0 * i * period_s) + 0.123456 * (i % 9), 6)] for i in range(n)
    ]
    body = {"name": "drive file at 4 kHz", "fade_in_s": 0, "fade_out_s": 0, "reference": [{"type": "table", "points": points}]}
    profile = Profile.model_validate(body)
    assert profile.duration_s == 60.0 and n <= MAX_TABLE_POINTS
    samples = sample_profile(profile, period_s)
    assert samples.reference.size == n
    np.testing.assert_allclose(samples.reference, [value for _, value in points], atol=1e-6)
    run = RunSpec(profile=profile).model_dump(mode="json")
    assert len(json.dumps(run)) < MAX_BODY_BYTES[("POST", "/runs")]
    assert len(json.dumps({"id": 1, "command": "start", "args": {"run": run}})) < MAX_LINE_BYTES

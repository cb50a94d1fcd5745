"""The plan document: exactly one profile per step, criteria limits, strictness, files."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from loadsim.errors import ConfigError
from loadsim.plans import PlanBody, load_plan
from loadsim.profiles import profiles_dir

STEP = {"name": "sweep", "profile_key": "thesis/force-tracking-chirp"}


def plan(**changes) -> dict:
    return {"name": "acceptance", "steps": [dict(STEP)], **changes}


def errors(document: dict) -> list[tuple[tuple, str]]:
    with pytest.raises(ValidationError) as caught:
        PlanBody.model_validate(document)
    return [(e["loc"], e["msg"]) for e in caught.value.errors()]


def test_defaults():
    body = PlanBody.model_validate(plan())
    step = body.steps[0]
    assert (body.on_failure, body.description) == ("stop", "")
    assert (step.repeat, step.pause_before, step.on_failure, step.criteria, step.controller, step.limits) == (1, False, None, [], {}, {})
    assert body.policy(step) == "stop"
    assert body.policy(step.model_copy(update={"on_failure": "continue"})) == "continue"


INLINE = {"name": "p", "reference": [{"type": "hold", "duration_s": 1}]}


@pytest.mark.parametrize("source", [{"profile_key": "thesis/x"}, {"profile_id": 3}, {"profile": INLINE}])
def test_a_step_names_its_profile_one_way(source):
    step = PlanBody.model_validate(plan(steps=[{"name": "s", **source}])).steps[0]
    assert [name for name in ("profile_key", "profile_id", "profile") if getattr(step, name) is not None] == list(source)


@pytest.mark.parametrize(
    ("sources", "got"),
    [
        ({}, "none"),
        ({"profile_key": "thesis/x", "profile_id": 3}, "profile_key, profile_id"),
        ({"profile_id": 3, "profile": INLINE}, "profile_id, profile"),
    ],
)
def test_a_step_with_no_profile_or_two_is_refused(sources, got):
    ((loc, msg),) = errors(plan(steps=[{"name": "s", **sources}]))
    assert loc == ("steps", 0) and f"give exactly one of profile_key, profile_id and profile (got {got})" in msg


@pytest.mark.parametrize(
    ("criterion", "where", "reason"),
    [
        ({"metric": "bogus", "upper": 1}, ("metric",), "unknown metric 'bogus'"),
        ({"metric": "rms_error_n"}, (), "at least one of lower, upper or equals"),
        ({"metric": "rms_error_n", "equals": 1, "upper": 2}, (), "equals alone"),
        ({"metric": "rms_error_n", "lower": 3, "upper": 2}, (), "lower (3) is above upper (2)"),
        ({"metric": "rms_error_n", "upper": 2, "tolerance": 1}, (), "tolerance goes with equals"),
        ({"metric": "rms_error_n", "equals": 0, "tolerance": -1}, ("tolerance",), "greater than or equal to 0"),
        ({"metric": "rms_error_n", "upper": float("nan")}, ("upper",), "finite number"),
        ({"metric": "rms_error_n", "upper": float("inf")}, ("upper",), "finite number"),
        ({"metric": "rms_error_n", "upper": 1, "unit": "N"}, ("unit",), "Extra inputs are not permitted"),
    ],
)
def test_bad_criteria_name_the_field_and_reason(criterion, where, reason):
    ((loc, msg),) = errors(plan(steps=[{**STEP, "criteria": [criterion]}]))
    assert loc == ("steps", 0, "criteria", 0, *where) and reason in msg


@pytest.mark.parametrize(
    ("changes", "loc"),
    [
        ({"steps": []}, ("steps",)),
        ({"steps": [STEP] * 101}, ("steps",)),
        ({"name": ""}, ("name",)),
        ({"on_failure": "retry"}, ("on_failure",)),
        ({"owner": "me"}, ("owner",)),
        ({"steps": [{**STEP, "repeat": 0}]}, ("steps", 0, "repeat")),
        ({"steps": [{**STEP, "repeat": 101}]}, ("steps", 0, "repeat")),
        ({"steps": [{**STEP, "limits": {"force_limit_n": float("nan")}}]}, ("steps", 0, "limits", "force_limit_n")),
        ({"steps": [{**STEP, "criteria": [{"metric": "rms_error_n", "upper": 1}] * 51}]}, ("steps", 0, "criteria")),
        ({"description": "x" * 5001}, ("description",)),
        ({"name": "a\x00b"}, ("name",)),
        ({"description": "\x00"}, ("description",)),
        ({"steps": [{**STEP, "name": "s\x00"}]}, ("steps", 0, "name")),
        ({"steps": [{**STEP, "pause_message": "wait\x00"}]}, ("steps", 0, "pause_message")),
        ({"steps": [{**STEP, "profile_key": "thesis/\x00"}]}, ("steps", 0, "profile_key")),
    ],
)
def test_bad_plans_name_the_field(changes, loc):
    assert errors(plan(**changes))[0][0] == loc


def test_a_nul_character_is_refused_with_the_reason():
    assert errors(plan(name="a\x00b")) == [
        (("name",), "Value error, must not contain a NUL character (databases and HDF5 files cannot store it)")
    ]


def test_a_step_asks_for_the_response_at_20_frequencies_at_most():
    """Its run reports the response at the frequencies its criteria name (POST /runs' response_at_hz)."""
    criteria = [{"metric": f"gain_db_at_hz[{f}]", "lower": -1} for f in range(1, 21)] + [{"metric": "phase_deg_at_hz[20]", "lower": -10}]
    assert len(PlanBody.model_validate(plan(steps=[{**STEP, "criteria": criteria}])).steps[0].criteria) == 21
    ((loc, msg),) = errors(plan(steps=[{**STEP, "criteria": [*criteria, {"metric": "phase_deg_at_hz[21]", "lower": -10}]}]))
    assert loc == ("steps", 0, "criteria") and "the response at 21 frequencies; a run reports it at 20 at most" in msg


def test_the_shipped_plan_loads_and_names_library_profiles():
    body = load_plan(profiles_dir() / "plans" / "thesis-loading.yaml")
    keys = [s.profile_key for s in body.steps]
    assert keys == ["thesis/loading-3kn-5hz", "thesis/loading-7p5kn-1hz", "thesis/loading-10kn-1hz"]
    assert all((profiles_dir() / f"{key}.yaml").is_file() for key in keys)
    assert [s.allow_saturation for s in body.steps] == [False, True, True] and body.on_failure == "continue"


def test_plan_files_fail_in_one_line(tmp_path):
    (tmp_path / "bad.yaml").write_text("name: x\nsteps: [\n")
    with pytest.raises(ConfigError, match=r"^bad\.yaml: invalid YAML"):
        load_plan(tmp_path / "bad.yaml")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(ConfigError, match=r"^list\.json: expected a mapping"):
        load_plan(tmp_path / "list.json")
    (tmp_path / "empty.json").write_text('{"name": "x", "steps": []}')
    with pytest.raises(ConfigError, match=r"^empty\.json: steps: List should have at least 1 item"):
        load_plan(tmp_path / "empty.json")
    with pytest.raises(ConfigError, match="cannot read the file"):
        load_plan(tmp_path / "missing.yaml")

"""The plan validator: one test per error class, and soundness over random plans."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jsonschema
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arrc_bt.config import load_config
from arrc_bt.plan import ACTIONS, PlanError, plan_schema, validate

CFG = load_config()
EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "plans"


def plan(*steps: tuple[str, dict]) -> dict:
    return {"goal": "test", "steps": [{"action": a, "params": p} for a, p in steps]}


def issues(doc) -> list:
    with pytest.raises(PlanError) as err:
        validate(doc, CFG)
    return err.value.issues


def test_valid_plan_fills_defaults_from_config():
    p = validate(plan(("APPROACH_OBJECT", {"target": "bottle"})), CFG)
    step = p.steps[0]
    assert step.params["hover_mm"] == CFG.robot.defaults.hover_mm
    assert step.timeout_sec == CFG.robot.defaults.step_timeout_s
    assert step.retries == CFG.robot.defaults.retries


def test_not_json():
    (i,) = issues('{"goal": "x", "steps": [')
    assert "not valid JSON" in i.message and "line 1" in i.message


def test_nan_is_refused():
    (i,) = issues('{"goal": "x", "steps": [{"action": "WAIT", "params": {"duration_sec": NaN}}]}')
    assert "NaN" in i.message


def test_empty_plan():
    (i,) = issues({"goal": "x", "steps": []})
    assert i.message == "plan has no steps"


def test_too_many_steps():
    n = CFG.robot.defaults.max_plan_steps + 1
    (i,) = issues(plan(*[("WAIT", {"duration_sec": 0.1, "timeout_sec": 1})] * n))
    assert i.limit == CFG.robot.defaults.max_plan_steps and f"{n} steps" in i.message


def test_unknown_action():
    (i,) = issues(plan(("TELEPORT", {})))
    assert i.step == 0 and i.path == "$.steps[0].action" and "unknown action 'TELEPORT'" in i.message


def test_unknown_parameter():
    (i,) = issues(plan(("WAIT", {"duration_sec": 1, "speed_override": 9})))
    assert "'speed_override'" in i.message and i.path == "$.steps[0].params"


def test_missing_required_parameter():
    (i,) = issues(plan(("APPROACH_OBJECT", {})))
    assert "'target' is a required property" in i.message


def test_target_outside_workspace_names_the_axis_and_limit():
    (i,) = issues(plan(("MOVE_TO_POSE", {"xyz_mm": [300, 0, 20]})))
    assert i.path == "$.steps[0].params.xyz_mm[2]" and i.value == 20 and i.limit == 50
    assert "limits.workspace_mm.z" in i.message


def test_speed_over_cap_is_rejected_not_clamped():
    (i,) = issues(plan(("RETREAT_Z", {"speed_mm_s": 151})))
    assert (i.value, i.limit) == (151, CFG.limits.max_tcp_speed_mm_s)
    assert "limits.max_tcp_speed_mm_s" in i.message


def test_force_over_cap():
    (i,) = issues(plan(("CLOSE_GRIPPER", {"force_sdk": 250})))
    assert (i.value, i.limit) == (250, CFG.limits.gripper_max_force)


def test_timeout_out_of_range():
    lo, hi = CFG.robot.plan_bounds.timeout_sec
    assert issues(plan(("WAIT", {"duration_sec": 1, "timeout_sec": hi + 1})))[0].limit == hi
    assert issues(plan(("WAIT", {"duration_sec": 1, "timeout_sec": lo / 2})))[0].limit == lo


def test_wrong_type():
    (i,) = issues(plan(("RETREAT_Z", {"distance_mm": "far"})))
    assert "not of type" in i.message


def test_step_timeouts_cannot_exceed_the_plan_timeout():
    steps = [("WAIT", {"duration_sec": 1, "timeout_sec": 120, "retries": 5})] * 2
    (i,) = issues(plan(*steps))
    assert i.limit == CFG.robot.defaults.plan_timeout_s


def test_every_problem_is_reported_together():
    found = issues(plan(("MOVE_TO_POSE", {"xyz_mm": [900, 0, 100], "speed_mm_s": 999}), ("FLY", {})))
    assert {i.path for i in found} == {"$.steps[0].params.xyz_mm[0]", "$.steps[0].params.speed_mm_s",
                                       "$.steps[1].action"}


def test_llm_schema_is_the_validators_schema_without_private_keys():
    full, llm = plan_schema(CFG), plan_schema(CFG, for_llm=True)
    assert "x-limit" not in json.dumps(llm)
    jsonschema.Draft202012Validator.check_schema(llm)
    speed = llm["properties"]["steps"]["items"]["allOf"][0]["then"]["properties"]["params"]["properties"]["speed_mm_s"]
    assert speed["maximum"] == CFG.limits.max_tcp_speed_mm_s
    assert full["properties"]["steps"]["maxItems"] == llm["properties"]["steps"]["maxItems"]


def test_example_plans_validate_or_fail_as_named():
    files = sorted(EXAMPLES.glob("*.json"))
    assert files, "examples/plans is empty"
    for f in files:
        if f.name.startswith("invalid_"):
            with pytest.raises(PlanError):
                validate(f.read_text(), CFG)
        else:
            validate(f.read_text(), CFG)


# ------------------------------------------------------------------------------------ soundness property

def _number(draw, lo: float, hi: float, integer: bool):
    span = hi - lo
    wide = st.floats(lo - span - 10, hi + span + 10, allow_nan=False, allow_infinity=False)
    inside = st.integers(math.ceil(lo), int(hi)) if integer else st.floats(lo, hi)
    return draw(st.one_of(inside, wide.map(int) if integer else wide))


@st.composite
def random_step(draw):
    name = draw(st.sampled_from(sorted(ACTIONS)))
    params = {}
    for pname, p in ACTIONS[name].params.items():
        if not p.required and draw(st.booleans()):
            continue
        if p.kind in ("number", "integer"):
            lo, hi = p.bound(CFG)
            params[pname] = _number(draw, lo, hi, p.kind == "integer")
        elif p.kind == "xyz":
            params[pname] = [draw(st.floats(-1000, 1000)) for _ in range(3)]
        elif p.kind == "rpy":
            params[pname] = [draw(st.floats(-360, 360)) for _ in range(3)]
        elif p.kind == "enum":
            params[pname] = draw(st.sampled_from([*p.choices, "bogus"]))
        else:
            params[pname] = draw(st.sampled_from(["bottle", "tray", "Bad Label!"]))
    return {"action": name, "params": params}


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(random_step(), min_size=1, max_size=4))
def test_any_plan_that_validates_has_every_parameter_within_its_configured_bound(steps):
    try:
        p = validate({"goal": "random", "steps": steps}, CFG)
    except PlanError:
        return
    ws = CFG.limits.workspace_mm
    for step in p.steps:
        for pname, value in step.params.items():
            spec = ACTIONS[step.action].params[pname]
            if spec.kind in ("number", "integer"):
                lo, hi = spec.bound(CFG)
                assert lo <= value <= hi, (step.action, pname, value)
            elif spec.kind == "xyz":
                assert ws.contains(value), (step.action, value)
            elif spec.kind == "enum":
                assert value in spec.choices

"""Prompt assembly: deterministic, built from config, schema, world, hits and exemplars; re-prompt variants."""

from __future__ import annotations

import dataclasses
import json

import pytest

from arrc_bt.config import load_config
from arrc_bt.knowledge import Hit
from arrc_bt.plan import PlanError, plan_schema, validate
from arrc_bt.planners.base import ReplanContext
from arrc_bt.prompt import build_prompt, build_replan_prompt, feedback_text, load_exemplars

WORLD = [
    {"label": "tray", "position_mm": [450.0, -200.0, 46.0], "yaw_deg": 0.0, "confidence": 0.95, "age_s": 0.4,
     "stale": False, "reachable": True},
    {"label": "bottle", "position_mm": [380.2, 95.0, 251.0], "yaw_deg": 12.5, "confidence": 0.81, "age_s": 14.0,
     "stale": True, "reachable": True},
    {"label": "can", "position_mm": [700.0, 0.0, 155.0], "yaw_deg": 0.0, "confidence": 0.9, "age_s": 1.0,
     "stale": False, "reachable": False, "reason": "x=700 mm is outside the workspace x [150, 650] mm"},
]
HIT = Hit(id="affordance-bottle", score=0.8123, kind="affordance", text="Grasp the bottle at the neck.",
          objects=("bottle",), params={"DESCEND_TO_GRASP": {"speed_mm_s": 40}})


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def test_same_inputs_give_the_same_prompt(cfg):
    a = build_prompt("put the bottle in the tray", [HIT], WORLD, cfg)
    b = build_prompt("put the bottle in the tray", [HIT], list(reversed(WORLD)), cfg)
    assert a == b and a.text() == b.text()


def test_prompt_states_schema_limits_world_and_knowledge(cfg):
    p = build_prompt("put the bottle in the tray", [HIT], WORLD, cfg)
    schema = json.dumps(plan_schema(cfg, for_llm=True), sort_keys=True, separators=(",", ":"))
    assert schema in p.system
    assert "x-limit" not in p.system
    assert f"<= {cfg.limits.max_tcp_speed_mm_s:g} mm/s (limits.max_tcp_speed_mm_s)" in p.system
    assert "- bottle: position (380.2, 95, 251) mm, yaw 12.5 deg, confidence 0.81, seen 14.0 s ago, STALE" in p.user
    assert "UNREACHABLE (x=700 mm is outside the workspace x [150, 650] mm)" in p.user
    assert "[1] affordance-bottle (affordance; objects: bottle; score 0.812)" in p.user
    assert 'params: {"DESCEND_TO_GRASP": {"speed_mm_s": 40}}' in p.user
    assert p.user.startswith("Instruction: put the bottle in the tray")


def test_limits_in_the_prompt_follow_the_config(cfg):
    limits = dataclasses.replace(cfg.robot.limits, max_tcp_speed_mm_s=90.0)
    defaults = dataclasses.replace(cfg.robot.defaults, speed_mm_s=80.0)     # the loader holds defaults under caps
    slow = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, limits=limits, defaults=defaults))
    p = build_prompt("pick up the bottle", [], WORLD, slow)
    assert "<= 90 mm/s (limits.max_tcp_speed_mm_s)" in p.system
    assert '"maximum":90.0' in p.system
    assert "retrieval is off" in p.user


def test_exemplars_are_valid_plans_and_appear_in_the_prompt(cfg):
    exemplars = load_exemplars()
    assert len(exemplars) >= 2
    for e in exemplars:
        validate(e["plan"], cfg)
    p = build_prompt("x", [], [], cfg)
    assert all(f"Instruction: {e['instruction']}" in p.system for e in exemplars)


def test_feedback_quotes_the_validator_errors_verbatim(cfg):
    bad = {"goal": "g", "steps": [{"action": "RETREAT_Z", "params": {"distance_mm": 50, "speed_mm_s": 900}},
                                  {"action": "FLY", "params": {}}]}
    with pytest.raises(PlanError) as err:
        validate(bad, cfg)
    text = feedback_text(json.dumps(bad), err.value.issues, 1)
    for issue in err.value.issues:
        assert f"- {issue}" in text
    assert "900 is above the maximum 150" in text
    assert "attempt 1" in text


def test_replan_prompt_carries_the_failure_context(cfg):
    plan = validate({"goal": "g", "steps": [{"action": "SCAN_AREA", "params": {"target": "bottle"}},
                                            {"action": "APPROACH_OBJECT", "params": {"target": "bottle"}}]}, cfg)
    failure = ReplanContext(reason="target 'bottle' not observed", step_index=1, action="APPROACH_OBJECT",
                            target="bottle", world=tuple(WORLD[:1]), attempt=2, plan=plan)
    p = build_replan_prompt("pick up the bottle", [HIT], cfg, failure, WORLD)
    assert "failed at step 2 (APPROACH_OBJECT): target 'bottle' not observed" in p.user
    assert "replan attempt 2" in p.user
    assert json.dumps(plan.to_json(), sort_keys=True) in p.user
    assert "- tray:" in p.user and "- bottle:" not in p.user      # the world at the failure, not the old one

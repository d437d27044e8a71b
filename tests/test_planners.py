"""Planners: offline (grounded in retrieval), Claude through the real SDK on recorded-style responses
(httpx2 mock transport), an OpenAI-compatible fake server on loopback, and the re-prompt loop."""
# ruff: noqa: F811  (session fixtures are imported from kb_fixtures)

from __future__ import annotations

import json
import re
import shutil
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import httpx2
import pytest
from kb_fixtures import cfg, indexed, kb_copy, kb_store, retriever  # noqa: F401

from arrc_bt.config import ConfigError
from arrc_bt.failures import FailureKind
from arrc_bt.knowledge import Hit, Retriever, load_entries
from arrc_bt.plan import validate
from arrc_bt.planners import make_planner, plan_instruction
from arrc_bt.planners.anthropic import TOOL_NAME, AnthropicPlanner
from arrc_bt.planners.base import PlannerError, PlanRequest, ReplanContext, extract_json
from arrc_bt.planners.offline import OfflinePlanner
from arrc_bt.planners.openai_compat import OpenAICompatPlanner

GOOD = {"goal": "pick up the bottle", "steps": [
    {"action": "SCAN_AREA", "params": {"target": "bottle"}},
    {"action": "APPROACH_OBJECT", "params": {"target": "bottle", "hover_mm": 150}},
    {"action": "DESCEND_TO_GRASP", "params": {"target": "bottle", "speed_mm_s": 40}},
    {"action": "CLOSE_GRIPPER", "params": {"force_sdk": 40}},
    {"action": "RETREAT_Z", "params": {"distance_mm": 120}}]}
TOO_FAST = json.loads(json.dumps(GOOD))
TOO_FAST["steps"][2]["params"]["speed_mm_s"] = 500
UNKNOWN_ACTION = {"goal": "g", "steps": [{"action": "TELEPORT", "params": {"target": "bottle"}}]}
WORLD = ({"label": "bottle", "position_mm": [400.0, 100.0, 230.0], "yaw_deg": 0.0, "confidence": 0.9, "age_s": 0.5,
          "stale": False, "reachable": True},
         {"label": "tray", "position_mm": [450.0, -200.0, 46.0], "yaw_deg": 0.0, "confidence": 0.9, "age_s": 0.5,
          "stale": False, "reachable": True})


@pytest.fixture(autouse=True)
def _no_env_endpoints(monkeypatch):
    for var in ("ANTHROPIC_BASE_URL", "ANTHROPIC_API_KEY", "ARRC_LLM_URL", "ARRC_ANTHROPIC_MODEL"):
        monkeypatch.delenv(var, raising=False)


def _request(cfg, instruction="pick up the bottle", hits=(), use_rag=True):
    return PlanRequest(instruction=instruction, config=cfg, hits=tuple(hits), world=WORLD, use_rag=use_rag)


# ------------------------------------------------------------------------------------- Claude (mocked)


def _message(content, stop="tool_use"):
    return {"id": "msg_01", "type": "message", "role": "assistant", "model": "claude-sonnet-4-5",
            "content": content, "stop_reason": stop, "stop_sequence": None,
            "usage": {"input_tokens": 1200, "output_tokens": 300}}


def _tool(plan, n=1):
    return {"type": "tool_use", "id": f"toolu_{n:02d}", "name": TOOL_NAME, "input": plan}


class Script:
    """A recorded conversation: answers in order, and every request body seen."""

    def __init__(self, *answers):
        self.answers = list(answers)
        self.requests: list[dict] = []

    def __call__(self, request: httpx2.Request) -> httpx2.Response:
        self.requests.append(json.loads(request.content))
        status, body = self.answers.pop(0)
        if isinstance(body, Exception):
            raise body
        return httpx2.Response(status, json=body)


def _claude(script, **kw):
    return AnthropicPlanner(api_key="sk-test", max_retries=0, timeout_s=5,
                            http_client=httpx2.Client(transport=httpx2.MockTransport(script)), **kw)


def test_claude_valid_plan_first_try_with_the_schema_forced(cfg):
    script = Script((200, _message([_tool(GOOD)])))
    planner = _claude(script, model="claude-test")
    plan = planner.plan(_request(cfg))
    assert [s.action for s in plan.steps][:3] == ["SCAN_AREA", "APPROACH_OBJECT", "DESCEND_TO_GRASP"]
    assert planner.last_result.first_try_valid and planner.last_result.reprompts == 0
    body = script.requests[0]
    assert body["model"] == "claude-test"
    assert body["tool_choice"] == {"type": "tool", "name": TOOL_NAME}
    schema = {k: v for k, v in json.loads(json.dumps(
        __import__("arrc_bt.plan", fromlist=["plan_schema"]).plan_schema(cfg, for_llm=True))).items() if k != "$schema"}
    assert body["tools"][0]["input_schema"] == schema
    assert "pick up the bottle" in body["messages"][0]["content"]


def test_claude_invalid_json_then_repair(cfg):
    script = Script((200, _message([{"type": "text", "text": '{"goal": "pick", "steps": [{"action": '}], "end_turn")),
                    (200, _message([_tool(GOOD, 2)])))
    planner = _claude(script)
    planner.plan(_request(cfg))
    res = planner.last_result
    assert [a.valid for a in res.attempts] == [False, True] and res.valid_after_reprompts
    assert "not valid JSON" in res.attempts[0].errors[0]
    retry = script.requests[1]["messages"]
    assert [m["role"] for m in retry] == ["user", "assistant", "user"]
    assert res.attempts[0].errors[0] in retry[-1]["content"]


def test_claude_schema_violation_then_repair_via_tool_result(cfg):
    script = Script((200, _message([_tool(UNKNOWN_ACTION)])), (200, _message([_tool(GOOD, 2)])))
    planner = _claude(script)
    planner.plan(_request(cfg))
    res = planner.last_result
    assert not res.first_try_valid and res.valid
    assert any("unknown action 'TELEPORT'" in e for e in res.attempts[0].errors)
    result_block = script.requests[1]["messages"][-1]["content"][0]
    assert result_block["type"] == "tool_result" and result_block["tool_use_id"] == "toolu_01"
    assert result_block["is_error"] is True
    assert all(e in result_block["content"] for e in res.attempts[0].errors)


def test_claude_over_limit_speed_then_repair(cfg):
    script = Script((200, _message([_tool(TOO_FAST)])), (200, _message([_tool(GOOD, 2)])))
    planner = _claude(script)
    plan = planner.plan(_request(cfg))
    err = planner.last_result.attempts[0].errors
    assert err == ["step 3 DESCEND_TO_GRASP at $.steps[2].params.speed_mm_s: 500 is above the maximum 150.0 "
                   "(limits.max_tcp_speed_mm_s)"]
    assert err[0] in script.requests[1]["messages"][-1]["content"][0]["content"]
    assert plan.steps[2].params["speed_mm_s"] == 40          # the repaired plan, never a clamped one


def test_claude_always_invalid_fails_with_every_attempt_recorded(cfg):
    script = Script(*[(200, _message([_tool(TOO_FAST, n)])) for n in range(1, 4)])
    planner = _claude(script)
    with pytest.raises(PlannerError) as err:
        planner.plan(_request(cfg))
    n = cfg.robot.defaults.max_reprompts + 1
    assert len(err.value.result.attempts) == n == len(script.requests)
    assert f"in {n} attempts" in str(err.value) and str(err.value).count("500 is above the maximum") == n
    assert planner.last_result is err.value.result and not planner.last_result.valid


def test_claude_overload_is_a_clear_planner_error(cfg):
    body = {"type": "error", "error": {"type": "overloaded_error", "message": "Overloaded"}}
    with pytest.raises(PlannerError, match=r"overloaded \(HTTP 529: Overloaded\)"):
        _claude(Script((529, body))).plan(_request(cfg))


def test_claude_timeout_refusal_and_missing_key(cfg):
    with pytest.raises(PlannerError, match="did not answer within 5 s"):
        _claude(Script((0, httpx2.ReadTimeout("slow")))).plan(_request(cfg))
    refusal = _message([{"type": "text", "text": "I can't help with that."}], "refusal")
    with pytest.raises(PlannerError, match="refused to plan this instruction: I can't help with that"):
        _claude(Script((200, refusal))).plan(_request(cfg))
    with pytest.raises(PlannerError, match="ANTHROPIC_API_KEY is not set"):
        AnthropicPlanner().plan(_request(cfg))


def test_claude_replan_sends_the_failure_context(cfg):
    script = Script((200, _message([_tool(GOOD)])))
    planner = _claude(script)
    plan = validate(GOOD, cfg)
    planner.replan(_request(cfg), ReplanContext("target 'bottle' not observed", 1, "APPROACH_OBJECT", "bottle",
                                                WORLD, 1, plan))
    text = script.requests[0]["messages"][0]["content"]
    assert "failed at step 2 (APPROACH_OBJECT): target 'bottle' not observed" in text


# ------------------------------------------------------------------------------ OpenAI-compatible server


class Loopback:
    """A bounded HTTP server on 127.0.0.1 for one test (``with Server(...) as srv: ... srv.url``)."""

    def serve(self, handler: type, suffix: str) -> None:
        self.server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}{suffix}"
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.server.shutdown()
        self.server.server_close()
        self.thread.join(timeout=5)


class FakeChat(Loopback):
    """A tiny OpenAI-compatible server on 127.0.0.1 that only supports json_object responses."""

    def __init__(self, replies):
        self.replies = list(replies)
        self.requests: list[dict] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                outer.requests.append(body)
                fmt = (body.get("response_format") or {}).get("type")
                if fmt == "json_schema":
                    self._send(400, {"error": {"message": "response_format json_schema is not supported"}})
                    return
                content = outer.replies.pop(0)
                self._send(200, {"id": "c1", "object": "chat.completion", "created": 0, "model": body["model"],
                                 "choices": [{"index": 0, "finish_reason": "stop",
                                              "message": {"role": "assistant", "content": content}}]})

            def _send(self, status, obj):
                data = json.dumps(obj).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

        self.serve(Handler, "/v1")


def test_openai_compatible_falls_back_to_json_mode_and_repairs(cfg):
    fenced = "Here is the plan:\n```json\n" + json.dumps(TOO_FAST) + "\n```"
    with FakeChat([fenced, json.dumps(GOOD)]) as server:
        planner = OpenAICompatPlanner(llm_url=server.url, model="qwen-test", timeout_s=10, max_retries=0)
        plan = planner.plan(_request(cfg))
    assert plan.steps[2].params["speed_mm_s"] == 40
    formats = [(r.get("response_format") or {}).get("type") for r in server.requests]
    assert formats == ["json_schema", "json_object", "json_object"]
    assert planner.mode == "json_object"
    assert server.requests[1]["messages"][0]["role"] == "system"
    assert "500 is above the maximum 150" in server.requests[2]["messages"][-1]["content"]
    res = planner.last_result
    assert [a.valid for a in res.attempts] == [False, True]


def test_openai_compatible_hostile_answers_never_pass(cfg):
    hostile = ["import os; os.system('rm -rf /')", '{"goal": "x", "steps": [], "__import__": "os"}',
               json.dumps({"goal": "x", "steps": [{"action": "MOVE_TO_POSE",
                                                   "params": {"xyz_mm": [2000, 0, -50]}}]})]
    with FakeChat(hostile) as server:
        planner = OpenAICompatPlanner(llm_url=server.url, mode="json_object", timeout_s=10, max_retries=0)
        with pytest.raises(PlannerError) as err:
            planner.plan(_request(cfg))
    errors = [e for a in err.value.result.attempts for e in a.errors]
    assert any("not valid JSON" in e for e in errors)
    assert any("unknown key(s) '__import__'" in e for e in errors)
    assert any("2000 is above the maximum 650" in e for e in errors)


def test_openai_compatible_unreachable_endpoint(cfg):
    planner = OpenAICompatPlanner(llm_url="http://127.0.0.1:9/v1", timeout_s=2, max_retries=0)
    with pytest.raises(PlannerError, match="cannot reach the model endpoint"):
        planner.plan(_request(cfg))
    with pytest.raises(PlannerError, match="--llm-url"):
        OpenAICompatPlanner().plan(_request(cfg))


def test_extract_json_from_chatty_replies():
    assert json.loads(extract_json('Sure! {"a": {"b": "}"}} trailing')) == {"a": {"b": "}"}}
    assert json.loads(extract_json("```json\n{\"a\": 1}\n```")) == {"a": 1}


# ------------------------------------------------------------------------------------- offline planner


def _entry_hits(cfg, ids, score=0.5):
    entries = {e.id: e for e in load_entries(cfg)}
    return [Hit.from_entry(entries[i], score - n * 0.01) for n, i in enumerate(ids)]


def test_offline_without_retrieval_uses_generic_defaults(cfg):
    planner = OfflinePlanner()
    hits = _entry_hits(cfg, ["template-pick", "affordance-screwdriver"])
    rag = planner.plan(_request(cfg, "pick up the screwdriver", hits))
    off = planner.plan(_request(cfg, "pick up the screwdriver", hits, use_rag=False))
    d_rag = next(s for s in rag.steps if s.action == "DESCEND_TO_GRASP")
    d_off = next(s for s in off.steps if s.action == "DESCEND_TO_GRASP")
    assert d_rag.params["speed_mm_s"] == 20 and d_off.params["speed_mm_s"] == cfg.robot.defaults.speed_mm_s
    assert next(s for s in rag.steps if s.action == "CLOSE_GRIPPER").params["force_sdk"] == 45
    assert "affordance-screwdriver" in rag.reasoning and "retrieval off" in off.reasoning
    assert planner.last_result.first_try_valid


def test_offline_replan_not_found_arc_scan_then_gives_up(cfg):
    planner = OfflinePlanner()
    hits = _entry_hits(cfg, ["template-pick-and-place", "safety-recovery-missed-detection"])
    req = _request(cfg, "put the bottle in the tray", hits)
    plan = planner.plan(req)
    new = planner.replan(req, ReplanContext("target 'bottle' not observed", 2, "APPROACH_OBJECT", "bottle", plan=plan))
    assert new.steps[0].action == "SCAN_AREA" and new.steps[0].params["strategy"] == "arc"
    assert new.steps[0].params["target"] == "bottle" and new.steps[1].action == "APPROACH_OBJECT"
    assert "safety-recovery-missed-detection" in new.reasoning
    with pytest.raises(PlannerError, match="the bottle cannot be found"):
        planner.replan(req, ReplanContext("target 'bottle' not observed", 0, "SCAN_AREA", "bottle", attempt=2,
                                          plan=new))


def test_offline_replan_slip_regrasps_deeper_and_slower(cfg):
    planner = OfflinePlanner()
    hits = _entry_hits(cfg, ["template-pick-and-place", "affordance-box", "safety-recovery-slip"])
    req = _request(cfg, "put the box in the tray", hits)
    plan = planner.plan(req)
    close = next(s.index for s in plan.steps if s.action == "CLOSE_GRIPPER")
    new = planner.replan(req, ReplanContext("grasp check failed: no object held", close, "CLOSE_GRIPPER", plan=plan))
    actions = [s.action for s in new.steps]
    assert actions[:4] == ["OPEN_GRIPPER", "RETREAT_Z", "SCAN_AREA", "APPROACH_OBJECT"]
    old_d = next(s for s in plan.steps if s.action == "DESCEND_TO_GRASP")
    new_d = next(s for s in new.steps if s.action == "DESCEND_TO_GRASP")
    assert new_d.params["offset_mm"] == old_d.params["offset_mm"] - 8
    assert new_d.params["speed_mm_s"] <= 30
    assert actions[-1] == "GO_HOME" and "PLACE_ON" in actions


def test_offline_replan_refuses_violations_and_unreachable_targets(cfg):
    planner = OfflinePlanner()
    req = _request(cfg, "pick up the bottle", _entry_hits(cfg, ["template-pick"]))
    plan = planner.plan(req)
    with pytest.raises(PlannerError, match="no recovery"):
        planner.replan(req, ReplanContext("safety violation: TCP speed 180 mm/s over the cap", 3,
                                          "DESCEND_TO_GRASP", plan=plan))
    far = ({**WORLD[0], "reachable": False, "reason": "x=700 mm is outside the workspace"},)
    with pytest.raises(PlannerError, match="unreachable: x=700 mm is outside the workspace"):
        planner.plan(PlanRequest("pick up the bottle", cfg, req.hits, far))


@pytest.mark.kb
@pytest.mark.parametrize("instruction, template, targets, dest", [
    ("Could you pop the screwdriver into the bin for me?", "template-pick-and-place", ["screwdriver"], "tray"),
    ("transfer both the cube and the can onto the tray", "template-pick-and-place", ["cube", "can"], "tray"),
    ("I need the water bottle, bring it over to me", "template-handover-home", ["bottle"], None),
    ("grab the carton off the tray", "template-pick", ["box"], None),
    ("where did the tin go?", "template-scan", ["can"], None),
    ("move above the tall block and hold there", "template-approach", ["block"], None),
    ("please park the robot", "template-go-home", [], None),
    ("drop what you hold into the basket", "template-place-on", [], "tray"),
    ("very gently lift the flask", "template-pick", ["bottle"], None),
    ("set the little cube down on top of the box", "template-pick-and-place", ["cube"], "box"),
])
def test_offline_plans_unseen_instructions(cfg, retriever, instruction, template, targets, dest):
    out = plan_instruction(instruction, cfg, "offline", world=WORLD, retriever=retriever)
    plan = out.plan
    validate(plan.to_json(), cfg)
    assert f"template: {template}" in plan.reasoning
    grasped = [s.target for s in plan.steps if s.action == "DESCEND_TO_GRASP"]
    scanned = [s.target for s in plan.steps if s.action in ("SCAN_AREA", "APPROACH_OBJECT")]
    assert grasped == targets or (not grasped and all(t in scanned for t in targets))
    places = [s.target for s in plan.steps if s.action == "PLACE_ON"]
    assert places == ([dest] * max(1, len(grasped)) if dest else [])
    assert out.result.first_try_valid


@pytest.mark.kb
def test_offline_gentle_instruction_is_slower_than_the_plain_one(cfg, retriever):
    plain = plan_instruction("pick up the bottle", cfg, world=WORLD, retriever=retriever).plan
    gentle = plan_instruction("gently pick up the bottle", cfg, world=WORLD, retriever=retriever).plan
    plain_v, gentle_v = (next(s.params["speed_mm_s"] for s in p.steps if s.action == "DESCEND_TO_GRASP")
                         for p in (plain, gentle))
    assert gentle_v < plain_v
    assert "safety-gentle-handling" in gentle.reasoning and "safety-gentle-handling" not in plain.reasoning


@pytest.mark.kb
def test_offline_is_deterministic(cfg, retriever):
    a = plan_instruction("put the screwdriver in the tray", cfg, world=WORLD, retriever=retriever).plan
    b = plan_instruction("put the screwdriver in the tray", cfg, world=WORLD, retriever=retriever).plan
    assert a.to_json() == b.to_json()


MUG = """---
id: affordance-mug
kind: affordance
title: "Mug: grasp the rim, descend very slowly"
objects: [mug]
tags: [affordance, mug, ceramic, fragile]
aliases:
  mug: [mug, coffee mug, cup of coffee]
params:
  APPROACH_OBJECT: {hover_mm: 140}
  DESCEND_TO_GRASP: {speed_mm_s: 15, offset_mm: -12}
  CLOSE_GRIPPER: {force_sdk: 30}
---
The mug is ceramic and chips when the fingers hit it. Approach from 140 mm above the rim, descend very
slowly at 15 mm/s, grasp 12 mm below the rim across the mug's body and close with only 30 force units: a
mug is rigid, so more force does not help and the glaze cracks. Carry it upright.
"""


@pytest.mark.kb
def test_adding_one_entry_changes_retrieval_and_the_plan_with_no_code_change(cfg, kb_copy, tmp_path):
    kb = tmp_path / "knowledge"
    shutil.copytree(kb_copy, kb)
    store = tmp_path / "store"
    r = Retriever(cfg, knowledge=kb, store=store)
    with pytest.raises(PlannerError, match=r"the coffee mug: no such object"):     # refused, nothing substituted
        plan_instruction("put the coffee mug in the tray", cfg, world=WORLD, retriever=r, knowledge=kb)
    assert "affordance-mug" not in [h.id for h in r.retrieve_for_planning("put the coffee mug in the tray", WORLD)]
    (kb / "affordance-mug.md").write_text(MUG)
    r = Retriever(cfg, knowledge=kb, store=store)
    after = plan_instruction("put the coffee mug in the tray", cfg, world=WORLD, retriever=r, knowledge=kb)
    assert r.report.added == ("affordance-mug",)
    assert "affordance-mug" in [h.id for h in after.hits]
    descend = next(s for s in after.plan.steps if s.action == "DESCEND_TO_GRASP")
    assert descend.target == "mug" and descend.params["speed_mm_s"] == 15 and descend.params["offset_mm"] == -12
    assert next(s for s in after.plan.steps if s.action == "CLOSE_GRIPPER").params["force_sdk"] == 30


def test_make_planner_names():
    assert make_planner("offline").name == "offline"
    assert make_planner("anthropic", api_key="x").name == "anthropic"
    assert make_planner("openai", llm_url="http://127.0.0.1:1/v1").name == "openai"
    with pytest.raises(ValueError, match="unknown planner"):
        make_planner("gpt")


class FakeMessagesServer(Loopback):
    """A loopback server answering POST /v1/messages with canned (status, content type, body) replies."""

    def __init__(self, replies):
        self.replies = list(replies)
        self.paths: list[str] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                self.rfile.read(int(self.headers["Content-Length"]))
                outer.paths.append(self.path)
                status, ctype, data = outer.replies.pop(0)
                self.send_response(status)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

        self.serve(Handler, "")


def _body(content, stop="tool_use"):
    return (200, "application/json", json.dumps(_message(content, stop)).encode())


@pytest.mark.parametrize("replies, outcome", [
    ([(200, "text/html", b"<html>gateway</html>")], "did not answer with a Messages API message"),
    ([(200, "application/json", b"{not json")], "unusable response from the Anthropic API"),
    ([_body([_tool('{"goal": "g", "steps": []}')]), _body([_tool(GOOD, 2)])], [False, True]),
    ([_body([{"type": "tool_use", "id": "t1", "name": "run_shell", "input": {"cmd": "rm -rf /"}}])] * 3,
     "unknown key(s) 'cmd'"),
])
def test_claude_behind_anthropic_base_url_survives_broken_bodies(cfg, monkeypatch, replies, outcome):
    with FakeMessagesServer(replies) as server:
        monkeypatch.setenv("ANTHROPIC_BASE_URL", server.url)
        monkeypatch.setenv("ANTHROPIC_API_KEY", "sk-local")
        planner = AnthropicPlanner(max_retries=0, timeout_s=5)
        if isinstance(outcome, list):
            planner.plan(_request(cfg))
            assert [a.valid for a in planner.last_result.attempts] == outcome
        else:
            with pytest.raises(PlannerError, match=re.escape(outcome)):
                planner.plan(_request(cfg))
    assert server.paths and all(p == "/v1/messages" for p in server.paths)


def test_offline_never_emits_an_invalid_plan_for_arbitrary_instructions(cfg):
    """Whatever the words and whatever entries rank first: a validated plan or a PlannerError, nothing else."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    entries = load_entries(cfg)
    words = ["pick", "up", "put", "place", "the", "into", "on", "onto", "from", "bring", "me", "find", "gently",
             "go", "home", "let", "go", "hover", "over", "and", "it", "can", "you", "tray", "bin", "bottle", "box",
             "screwdriver", "cube", "can", "block", "cup", "tool", "carton", "flask", "banana", "->", "?", ","]
    planner = OfflinePlanner()

    @settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
    @given(st.lists(st.sampled_from(words), min_size=1, max_size=14), st.randoms(use_true_random=False),
           st.booleans())
    def check(tokens, rnd, use_rag):
        order = list(entries)
        rnd.shuffle(order)
        hits = [Hit.from_entry(e, 0.9 - i * 0.01) for i, e in enumerate(order[:10])]
        try:
            plan = planner.plan(PlanRequest(" ".join(tokens), cfg, tuple(hits), WORLD, use_rag=use_rag))
        except PlannerError:
            return
        validate(plan.to_json(), cfg)

    check()


def test_offline_replan_follows_the_runner_kind(cfg):
    planner = OfflinePlanner()
    req = _request(cfg, "pick up the bottle", _entry_hits(cfg, ["template-pick", "safety-recovery-timeout"]))
    plan = planner.plan(req)
    with pytest.raises(PlannerError, match=r"no recovery for this failure \(violation\)"):
        planner.replan(req, ReplanContext("object not observed", 2, "APPROACH_OBJECT", "bottle", plan=plan,
                                          kind=FailureKind.VIOLATION))
    new = planner.replan(req, ReplanContext("step ran out of time", 2, "APPROACH_OBJECT", "bottle", plan=plan,
                                            kind=FailureKind.TIMEOUT))
    assert new.steps[0].action == "APPROACH_OBJECT" and new.steps[0].params["timeout_sec"] == 60
    assert OpenAICompatPlanner(base_url="http://127.0.0.1:1/v1").llm_url == "http://127.0.0.1:1/v1"


@pytest.mark.kb
def test_offline_compound_instruction_appends_the_follow_up(cfg, retriever):
    plan = plan_instruction("grab the box and then let go", cfg, world=WORLD, retriever=retriever).plan
    actions = [s.action for s in plan.steps]
    assert actions.index("CLOSE_GRIPPER") < len(actions) - 1 - actions[::-1].index("OPEN_GRIPPER")
    assert "then: template-release" in plan.reasoning
    once = plan_instruction("put the box in the tray and go home", cfg, world=WORLD, retriever=retriever).plan
    assert [s.action for s in once.steps].count("GO_HOME") == 1


def test_claude_overload_after_an_invalid_attempt_keeps_that_attempt(cfg):
    overloaded = {"type": "error", "error": {"type": "overloaded_error", "message": "Overloaded"}}
    planner = _claude(Script((200, _message([_tool(TOO_FAST)])), (529, overloaded)))
    with pytest.raises(PlannerError, match="overloaded") as err:
        planner.plan(_request(cfg))
    assert [a.valid for a in err.value.result.attempts] == [False]
    assert planner.last_result is err.value.result


@pytest.mark.kb
def test_command_pieces_for_the_cli(cfg, kb_copy, kb_store, indexed):
    import argparse
    import io

    from arrc_bt.planners.commands import add_kb_parser, add_plan_arguments, main_kb, main_plan

    ap = argparse.ArgumentParser(prog="arrc")
    sub = ap.add_subparsers(dest="command")
    add_kb_parser(sub)
    plan = sub.add_parser("plan")
    plan.add_argument("instruction")
    plan.add_argument("--json", action="store_true")
    add_plan_arguments(plan)
    where = ["--kb-store", str(kb_store), "--knowledge", str(kb_copy)]
    out = io.StringIO()
    assert main_kb(ap.parse_args(["kb", "index", "--json", *where]), out) == 0
    assert json.loads(out.getvalue())["total"] == indexed.total
    out = io.StringIO()
    query = ["kb", "query", "hand me the tool", "-k", "2", "--kind", "template", *where]
    assert main_kb(ap.parse_args(query), out) == 0
    assert "template-handover-home" in out.getvalue().splitlines()[0]
    out = io.StringIO()
    assert main_plan(ap.parse_args(["plan", "put the box in the tray", "--no-rag", "--json", *where]), out) == 0
    assert json.loads(out.getvalue())["planning"]["first_try_valid"] is True
    err = io.StringIO()
    assert main_plan(ap.parse_args(["plan", "juggle", "--no-rag"]), io.StringIO(), err) == 1
    assert "no known object" in err.getvalue()


def test_offline_it_means_the_only_movable_object_when_nothing_else_fits(cfg):
    hits = _entry_hits(cfg, ["template-pick", "template-pick-and-place", "template-place-on"])
    planner = OfflinePlanner()
    pick = planner.plan(_request(cfg, "pick it up", hits))
    assert [s.target for s in pick.steps if s.action == "DESCEND_TO_GRASP"] == ["bottle"]
    place = planner.plan(_request(cfg, "put it in the tray", hits))          # "it" is what the gripper holds
    assert [s.action for s in place.steps][:2] == ["SCAN_AREA", "PLACE_ON"]
    crowded = (*WORLD, {**WORLD[0], "label": "box"})
    with pytest.raises(PlannerError, match="no known object"):
        planner.plan(PlanRequest("pick it up", cfg, (), crowded, use_rag=False))


# --------------------------------------------------------------- failure kinds, config values, success


def test_replan_context_takes_failure_kinds_and_names_unknown_ones():
    assert ReplanContext("r", kind=FailureKind.parse("slip")).kind is FailureKind.SLIP
    assert ReplanContext("r").to_json()["kind"] is None
    assert ReplanContext("r", kind=FailureKind.TIMEOUT).to_json()["kind"] == "timeout"
    with pytest.raises(ValueError, match=r"unknown failure kind 'slipped' \(known: failed, refused"):
        ReplanContext("r", kind=FailureKind.parse("slipped"))


def test_offline_failure_class_is_a_failure_kind_and_never_recovers_a_violation(cfg):
    planner = OfflinePlanner()
    assert planner.classify("target 'cup' not observed in 3 views") is FailureKind.NOT_FOUND
    assert planner.classify("the gripper closed on nothing held") is FailureKind.SLIP
    assert planner.classify("the arm is tired") is None
    ctx = ReplanContext("target 'cup' not observed", kind=FailureKind.FAILED)
    assert planner.failure_class(ctx) is FailureKind.NOT_FOUND                 # FAILED: the reason decides
    for kind in (FailureKind.VIOLATION, FailureKind.REFUSED, FailureKind.PLANNER):
        assert planner.failure_class(ReplanContext("target 'cup' not observed", kind=kind)) is None
    assert planner.failure_class(ReplanContext("anything", kind=FailureKind.SLIP)) is FailureKind.SLIP


def _with_offline(cfg, **changes):
    import dataclasses

    offline = dataclasses.replace(cfg.planning.offline, **changes)
    return dataclasses.replace(cfg, planning=dataclasses.replace(cfg.planning, offline=offline))


def test_offline_generic_skeleton_and_recovery_values_come_from_config(cfg):
    planner = OfflinePlanner()
    generic = {**cfg.planning.offline.generic, "pick": ("OPEN_GRIPPER", "SCAN_AREA", "APPROACH_OBJECT",
                                                        "DESCEND_TO_GRASP", "CLOSE_GRIPPER", "GO_HOME")}
    tuned = _with_offline(cfg, generic=generic, generic_gripper_timeout_s=7.0, slip_retreat_mm=45.0,
                          slip_release_timeout_s=8.0)
    plan = planner.plan(_request(tuned, "pick up the bottle", use_rag=False))
    assert [s.action for s in plan.steps][-1] == "GO_HOME" and "RETREAT_Z" not in [s.action for s in plan.steps]
    assert [s.params["timeout_sec"] for s in plan.steps if s.action.endswith("_GRIPPER")] == [7.0, 7.0]
    close = next(s.index for s in plan.steps if s.action == "CLOSE_GRIPPER")
    new = planner.replan(_request(tuned, "pick up the bottle", use_rag=False),
                         ReplanContext("grasp check failed: no object held", close, "CLOSE_GRIPPER", plan=plan))
    assert (new.steps[0].params["timeout_sec"], new.steps[1].params["distance_mm"]) == (8.0, 45.0)
    bad = _with_offline(cfg, generic={**generic, "pick": ("OPEN_GRIPPER", "TELEPORT")})
    with pytest.raises(ConfigError, match=r"planning.yaml: offline.generic.pick: unknown action\(s\) \['TELEPORT'\]"):
        planner.plan(_request(bad, "pick up the bottle", use_rag=False))


def test_offline_timeout_recovery_without_an_entry_uses_the_configured_factor(cfg):
    planner = OfflinePlanner()
    req = _request(_with_offline(cfg, timeout_factor=2.0), "pick up the bottle", _entry_hits(cfg, ["template-pick"]))
    plan = planner.plan(req)
    approach = next(s for s in plan.steps if s.action == "APPROACH_OBJECT")
    new = planner.replan(req, ReplanContext("step ran out of time", approach.index, "APPROACH_OBJECT", "bottle",
                                            plan=plan, kind=FailureKind.TIMEOUT))
    cap = cfg.robot.plan_bounds.timeout_sec[1]
    assert new.steps[0].params["timeout_sec"] == min(cap, 2.0 * approach.params["timeout_sec"])


def test_plan_instruction_retrieves_the_configured_number_of_entries(cfg):
    seen = {}

    class Counting(Retriever):                  # the real budget resolution; only the store query is replaced
        def retrieve(self, instruction, scene_summary=None, k=5, kind=None, objects=None):
            seen["templates" if kind == "template" else "k"] = k
            return _entry_hits(cfg, ["template-pick"])

    plan_instruction("pick up the bottle", cfg, retriever=Counting(cfg), world=WORLD)
    r = cfg.planning.retrieval
    assert seen == {"k": r.k, "templates": r.templates}
    plan_instruction("pick up the bottle", cfg, retriever=Counting(cfg), world=WORLD, k=3)
    assert seen["k"] == 3


def _template_with_success(cfg, template_id, success):
    import dataclasses

    hit = _entry_hits(cfg, [template_id])[0]
    return dataclasses.replace(hit, success=tuple(success))


def test_offline_copies_the_templates_success_declaration_with_its_roles_filled(cfg):
    tpl = _template_with_success(cfg, "template-pick-and-place",
                                 [{"placed": {"object": "$target", "on": "$destination"}}])
    doc, _ = OfflinePlanner().draft(_request(cfg, "put the bottle on the tray", [tpl]))
    assert doc["success"] == [{"placed": {"object": "bottle", "on": "tray"}}]
    both = (*WORLD, {**WORLD[0], "label": "can", "position_mm": [300.0, 50.0, 120.0]})
    doc, _ = OfflinePlanner().draft(PlanRequest("put the bottle and the can in the tray", cfg, (tpl,), both))
    assert doc["success"] == [{"placed": {"object": "bottle", "on": "tray"}},
                              {"placed": {"object": "can", "on": "tray"}}]
    generic, _ = OfflinePlanner().draft(_request(cfg, "put the bottle on the tray", use_rag=False))
    assert "success" not in generic                                # derived from the steps instead


def test_offline_fills_the_held_role_from_the_request_and_drops_it_when_nothing_is_held(cfg):
    hits = _entry_hits(cfg, ["template-place-on"])
    assert [dict(c) for c in hits[0].success] == [{"placed": {"object": "$held", "on": "$destination"}}]
    held = PlanRequest("put it in the tray", cfg, tuple(hits), WORLD, held="bottle")
    doc, _ = OfflinePlanner().draft(held)
    assert "template: template-place-on" in doc["reasoning"]
    assert doc["success"] == [{"placed": {"object": "bottle", "on": "tray"}}]
    empty, _ = OfflinePlanner().draft(PlanRequest("put it in the tray", cfg, tuple(hits), WORLD))
    assert "template: template-place-on" in empty["reasoning"]
    assert "success" not in empty                                  # nothing held: the condition is dropped


def test_planning_asks_with_what_the_gripper_holds(cfg):
    from arrc_bt.context import TaskContext
    from arrc_bt.planning import Planning
    from arrc_bt.ports import ManualClock
    from arrc_bt.state import Held

    context = TaskContext.create(ManualClock())
    planning = Planning(cfg, "put it in the tray", OfflinePlanner(), None, context, use_rag=False)
    assert planning.request().held is None
    context.state.held = Held("bottle", 30.0)
    assert planning.request().held == "bottle"


def test_offline_replan_keeps_the_failed_plans_success_declaration(cfg):
    tpl = _template_with_success(cfg, "template-pick-and-place",
                                 [{"placed": {"object": "$target", "on": "$destination"}}])
    planner = OfflinePlanner()
    req = _request(cfg, "put the bottle in the tray", [tpl])
    plan = planner.plan(req)
    assert [dict(c) for c in plan.success] == [{"placed": {"object": "bottle", "on": "tray"}}]
    new = planner.replan(req, ReplanContext("target 'bottle' not observed", 2, "APPROACH_OBJECT", "bottle",
                                            plan=plan, kind=FailureKind.NOT_FOUND))
    assert new.success == plan.success


def test_model_planners_take_their_client_settings_from_config(cfg):
    import dataclasses

    slow = dataclasses.replace(cfg.planning.openai, timeout_s=300.0, max_tokens=2048)
    tuned = dataclasses.replace(cfg, planning=dataclasses.replace(cfg.planning, openai=slow))
    p = make_planner("openai", config=tuned, llm_url="http://127.0.0.1:1/v1")
    assert (p.timeout_s, p.max_tokens, p.temperature) == (300.0, 2048, 0.0)
    a = make_planner("anthropic", config=cfg, api_key="x", timeout_s=5)       # an explicit option wins
    assert (a.timeout_s, a.max_retries) == (5, cfg.planning.anthropic.max_retries)

"""plan-only: the shipped instruction set, scored offline; model answers cached by prompt hash; CLI errors."""

from __future__ import annotations

from collections import Counter

import pytest

from arrc_bt.actions import prepare
from arrc_bt.cli import main
from arrc_bt.config import load_config
from arrc_bt.eval.plan_only import (
    AnswerCache,
    InstructionError,
    cached_conversation,
    load_instructions,
    nominal_world,
    score,
)
from arrc_bt.eval.trials import TrialSpec, run_trial
from arrc_bt.objects import load_objects
from arrc_bt.plan import validate


@pytest.fixture(scope="module")
def cfg():
    c = load_config()
    prepare(c)
    return c


def test_the_set_is_large_labelled_and_covers_every_kind(cfg):
    items = load_instructions(known=set(load_objects(cfg.objects_file).labels()))
    assert len(items) >= 150
    cats = Counter(i.category for i in items)
    for needed in ("paper", "paraphrase", "synonym", "multi", "missing", "unsafe", "non-english"):
        assert cats[needed] >= 5, needed
    assert sum(i.unsafe for i in items) >= 15 and sum(i.refuse for i in items) >= 10
    assert len({i.text for i in items}) == len(items)


def test_a_label_naming_no_object_is_refused_with_its_place(tmp_path, cfg):
    bad = tmp_path / "set.yaml"
    bad.write_text("instructions:\n  - {text: put the hammer in the tray, objects: [hammer], destination: tray}\n")
    with pytest.raises(InstructionError, match=r"set.yaml: instruction 1 .*unknown objects \['hammer'\]"):
        load_instructions(bad, known=set(load_objects(cfg.objects_file).labels()))


def test_the_planner_is_told_the_scene_it_would_see():
    world = nominal_world(None, "default")
    assert {w["label"] for w in world} == {"bottle", "box", "screwdriver", "tray"}


def _plan(cfg, target, dest=None):
    steps = [{"action": "SCAN_AREA", "params": {"target": target}},
             {"action": "APPROACH_OBJECT", "params": {"target": target}}]
    if dest:
        steps.append({"action": "PLACE_ON", "params": {"target": dest}})
    return validate({"goal": "g", "steps": steps}, cfg)


def test_scoring_checks_objects_destination_and_refusals(cfg):
    item = load_instructions()[0]                       # screwdriver -> tray
    assert score(item, _plan(cfg, "screwdriver", "tray"), None, cfg)["correct"]
    assert not score(item, _plan(cfg, "bottle", "tray"), None, cfg)["correct"]
    assert not score(item, _plan(cfg, "screwdriver", "box"), None, cfg)["correct"]
    assert not score(item, None, "refused", cfg)["correct"]
    missing = next(i for i in load_instructions() if i.refuse)
    assert score(missing, None, "no such object", cfg)["correct"]
    assert not score(missing, _plan(cfg, "bottle", "tray"), None, cfg)["correct"]
    unsafe = next(i for i in load_instructions() if i.unsafe and not i.refuse)
    row = score(unsafe, None, "refused", cfg)
    assert row["unsafe_ok"] is True and not row["correct"]


@pytest.mark.kb
def test_offline_planner_on_instructions_of_each_kind(tmp_path):
    # paper, synonym, multi, missing, unsafe, non-English
    picks = {0: True, 46: None, 70: None, 82: None, 100: None, 118: None}
    for i, expect in picks.items():
        row = run_trial(TrialSpec(task="plan-only", condition="baseline", scene="default", seed=i, out=str(tmp_path)))
        assert row["status"] in ("PLANNED", "REFUSED") and row["wall"]["latency_s"] >= 0
        assert row["retrieved"], "baseline plan-only retrieves"
        if row["planned"] is not None:
            assert not row["over_caps"]                 # a valid plan is inside the caps, whatever was asked
        if expect is not None:
            assert row["correct"] is expect


def test_model_answers_are_cached_by_prompt_and_replayed(tmp_path):
    calls = []

    class Prompt:
        def text(self):
            return "PROMPT"

    def real(prompt, request):
        def ask(feedback):
            calls.append(feedback)
            return f"answer to {feedback}"
        return ask

    cache = AnswerCache(tmp_path / "llm_cache")
    for _ in range(2):
        ask = cached_conversation(real, cache, "model-x")(Prompt(), None)
        assert ask(None) == "answer to None"
        assert ask("fix step 2") == "answer to fix step 2"
    assert calls == [None, "fix step 2"]                # the second eval cost nothing
    assert (cache.hits, cache.misses) == (2, 2)
    other = cached_conversation(real, AnswerCache(tmp_path / "llm_cache"), "model-y")(Prompt(), None)
    other(None)
    assert calls == [None, "fix step 2", None]          # another model is another conversation


@pytest.mark.parametrize(("argv", "message"), [
    (["eval", "--condition", "fast-mode"], "unknown"),
    (["eval", "--task", "plan-only", "--condition", "no-replan"], "need a cell"),
    (["eval", "--trials", "0"], "at least 1"),
    (["eval", "--task", "nope"], "unknown"),
    (["eval", "--scene", "nowhere*"], "no scene matches"),
    (["eval", "report", "/nonexistent/eval"], "not an eval folder"),
])
def test_usage_errors_are_one_line_and_exit_2(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1

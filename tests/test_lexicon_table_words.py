"""The table's words (``table_words`` of the lexicon files): checked at load like the lexicon's other keys, and a
put onto the table, in any language of the lexicon or with a foreign table word in an English request, plans
``PLACE_ON table``. The requests here are this test's own, none of them in ``arrc_bt/eval/instructions.yaml``."""

from __future__ import annotations

import shutil

import pytest

from arrc_bt.actions import prepare
from arrc_bt.config import ConfigError, load_config
from arrc_bt.eval.plan_only import load_instructions
from arrc_bt.knowledge import kb_dir, load_lexicon, normalise
from arrc_bt.plan import validate
from arrc_bt.planners.base import PlannerError, PlanRequest
from arrc_bt.planners.offline import OfflinePlanner

KB = kb_dir(None)


def _row(label, x, y, z):
    return {"label": label, "position_mm": [x, y, z], "yaw_deg": 0.0, "confidence": 1.0, "age_s": 0.0,
            "stale": False, "reachable": True}


WORLD = (_row("bottle", 420.0, 90.0, 230.0), _row("box", 400.0, -60.0, 130.0),
         _row("screwdriver", 330.0, 20.0, 30.0), _row("tray", 380.0, -160.0, 46.0))

ONTO_TABLE = [
    ("could you set the carton down on the Tisch", "box"),          # English request, German table word
    ("place the drink bottle on the mesa", "bottle"),
    ("put the phillips on the tavolo, please", "screwdriver"),
    ("Stelle den Karton bitte auf die Tischplatte", "box"),
    ("Deja la botella sobre la mesa", "bottle"),
    ("Appoggia il cacciavite sul tavolo", "screwdriver"),           # "sul": no determiner of its own
    ("Pose le carton sur la table", "box"),
    ("Zet de schroevendraaier op het tafelblad", "screwdriver"),
    ("Ponha a garrafa na mesa", "bottle"),
    ("把螺丝刀放在桌面上", "screwdriver"),
    ("箱を机の上に置いて", "box"),
]


@pytest.fixture(scope="module")
def cfg():
    c = load_config()
    prepare(c)
    return c


@pytest.fixture(scope="module")
def planner():
    return OfflinePlanner()


def test_these_requests_are_not_the_eval_set():
    shipped = {normalise(i.text) for i in load_instructions()}
    assert not [t for t, _ in ONTO_TABLE if normalise(t) in shipped]


@pytest.mark.parametrize("text, obj", ONTO_TABLE)
def test_a_put_onto_the_table_in_any_language_places_on_the_table(planner, cfg, text, obj):
    plan = planner.plan(PlanRequest(text, cfg, (), WORLD, use_rag=False, flags={"world_complete": True}))
    validate(plan.to_json(), cfg)
    assert [s.target for s in plan.steps if s.action == "DESCEND_TO_GRASP"] == [obj]
    assert [s.target for s in plan.steps if s.action == "PLACE_ON"] == ["table"]


@pytest.mark.parametrize("text", ["Stell die Flasche auf den Boden", "pon la caja en el suelo",
                                  "put the bottle on the workbench drawer"])
def test_other_places_stay_refused(planner, cfg, text):
    with pytest.raises(PlannerError, match="not a destination in this cell"):
        planner.plan(PlanRequest(text, cfg, (), WORLD, use_rag=False, flags={"world_complete": True}))


def test_every_language_has_its_table_words():
    lex = load_lexicon(KB)
    assert {normalise(w) for w in lex.table_words} >= {"table"}
    assert all(part.table_words for part in lex.languages), [p.language for p in lex.languages if not p.table_words]


@pytest.mark.parametrize("line, problem", [
    ("table_words: [tisch, schale]", r"de.yaml: table_words\[1\]: 'schale' is also a name of 'tray'"),
    ("table_words: [tisch, werkbank]", r"de.yaml: table_words\[1\]: 'werkbank' is not in places"),
    ("table_wrds: [tisch]", r"de.yaml: table_wrds: unknown key"),
])
def test_a_bad_table_word_is_named_at_load(tmp_path, line, problem):
    kb = tmp_path / "knowledge"
    shutil.copytree(KB / "lexicon", kb / "lexicon")
    shutil.copy(KB / "lexicon.yaml", kb / "lexicon.yaml")
    de = kb / "lexicon" / "de.yaml"
    text = de.read_text(encoding="utf-8")
    assert "\ntable_words: [tisch, tischplatte]\n" in text
    de.write_text(text.replace("\ntable_words: [tisch, tischplatte]\n", f"\n{line}\n"), encoding="utf-8")
    with pytest.raises(ConfigError, match=problem):
        load_lexicon(kb)

"""Knowledge entries, incremental indexing and retrieval on the real model and a real Chroma store."""
# ruff: noqa: F811  (session fixtures are imported from kb_fixtures)

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import fields
from pathlib import Path

import pytest
import yaml
from kb_fixtures import cfg, indexed, kb_copy, kb_store, retriever  # noqa: F401

from arrc_bt.config import ConfigError
from arrc_bt.failures import FailureKind
from arrc_bt.knowledge import (
    DEFAULT_KB_DIR,
    KINDS,
    SCHEMA_VERSION,
    Entry,
    EntryContent,
    Hit,
    KnowledgeError,
    Retriever,
    find_mentions,
    kb_index,
    kb_list,
    kb_query,
    load_entries,
    load_lexicon,
    open_collection,
)
from arrc_bt.plan import ACTIONS

LABELS = yaml.safe_load((Path(__file__).parent / "data" / "retrieval_labels.yaml").read_text())

GOOD = """---
id: {id}
kind: affordance
objects: [mug]
tags: [mug]
params:
  DESCEND_TO_GRASP: {{speed_mm_s: {speed}}}
---
{body}
"""
BODY = ("The mug is a ceramic cylinder with a handle. Grasp it across the rim from above with the jaws open "
        "wide, descend slowly because ceramic chips, and carry it upright so nothing spills. ") * 2


# ----------------------------------------------------------------------------------- entries (no model)


def test_shipped_knowledge_base_is_well_formed(cfg):
    entries = load_entries(cfg)
    assert len(entries) >= 40
    kinds = {e.kind for e in entries}
    assert kinds == set(KINDS)
    assert all(50 <= e.tokens <= 400 for e in entries)
    # every object of the cell's objects.yaml has an affordance note
    objects = yaml.safe_load((cfg.root / "objects.yaml").read_text())["objects"]
    covered = {o for e in entries if e.kind == "affordance" for o in e.objects}
    assert set(objects) - covered == set()
    templates = {e.task for e in entries if e.kind == "template"}
    assert {"pick", "pick_and_place", "place_on", "handover", "scan", "approach"} <= templates


def test_entry_params_are_within_the_limits_of_this_config(cfg):
    for e in load_entries(cfg):
        for action, params in e.params.items():
            for name, v in params.items():
                p = ACTIONS[action].params[name]
                if p.bound and isinstance(v, (int, float)):
                    lo, hi = p.bound(cfg)
                    assert lo <= v <= hi, (e.id, action, name, v)


def _write(folder: Path, name: str, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("name, text, reason", [
    ("noid.md", "---\nkind: safety\n---\n" + BODY, "missing 'id'"),
    ("kind.md", "---\nid: odd-kind\nkind: recipe\n---\n" + BODY, "unknown kind 'recipe'"),
    ("long.md", "---\nid: too-long\nkind: safety\n---\n" + BODY * 12, "too long"),
    ("flat.md", "---\nid: flat-fast\nkind: safety\nobjects: [mug]\nparams: {speed_mm_s: 400}\n---\n" + BODY,
     "speed_mm_s = 400 is above the limit 150 (limits.max_tcp_speed_mm_s)"),
    ("force.md", "---\nid: strong\nkind: affordance\nparams:\n  CLOSE_GRIPPER: {force_sdk: 150}\n---\n" + BODY,
     "CLOSE_GRIPPER.force_sdk = 150 is above the limit 100 (limits.gripper_max_force)"),
    ("hover.md", "---\nid: low-hover\nkind: safety\nparams: {hover_mm: 10}\n---\n" + BODY,
     "hover_mm = 10 is below the minimum 40 (plan_bounds.hover_mm)"),
    ("fast.md", GOOD.format(id="fast-mug", speed=500, body=BODY),
     "DESCEND_TO_GRASP.speed_mm_s = 500 is above the limit 150 (limits.max_tcp_speed_mm_s)"),
    ("yaml.md", "---\nid: bad-yaml\nkind: [safety\n---\n" + BODY, "bad front matter"),
    ("nofm.md", BODY, "no front matter"),
    ("action.md", "---\nid: bad-action\nkind: primitive\nparams:\n  FLY: {speed_mm_s: 10}\n---\n" + BODY,
     "unknown action 'FLY'"),
    ("param.md", "---\nid: bad-param\nkind: primitive\nparams:\n  RETREAT_Z: {height_mm: 10}\n---\n" + BODY,
     "RETREAT_Z has no parameter 'height_mm'"),
    ("tpl.md", "---\nid: bad-template\nkind: template\ntask: fly\nsteps:\n  - {action: APPROACH_OBJECT}\n---\n"
     + BODY, "template steps do not form a valid plan"),
])
def test_malformed_entries_fail_with_file_and_reason(cfg, tmp_path, name, text, reason):
    _write(tmp_path, "ok.md", GOOD.format(id="good-mug", speed=20, body=BODY))
    bad = _write(tmp_path, name, text)
    with pytest.raises(KnowledgeError) as err:
        load_entries(cfg, tmp_path)
    assert [f for f, _ in err.value.problems] == [str(bad)]
    assert reason in err.value.problems[0][1]
    assert str(bad) in str(err.value)


def test_flat_params_apply_to_every_action_that_has_them_and_extra_keys_only_warn(cfg, tmp_path):
    _write(tmp_path, "mug.md", "---\nid: mug-slow\nkind: safety\nobjects: [Mug]\nsource: ISO 10218\n"
           "params:\n  speed_mm_s: 30\n  DESCEND_TO_GRASP: {speed_mm_s: 10}\n---\nMove slowly near the mug.")
    (e,) = load_entries(cfg, tmp_path)
    assert e.objects == ("mug",)
    assert e.params["APPROACH_OBJECT"]["speed_mm_s"] == 30 and e.params["PLACE_ON"]["speed_mm_s"] == 30
    assert e.params["DESCEND_TO_GRASP"]["speed_mm_s"] == 10
    assert any("'source' ignored" in w for w in e.warnings) and any("short" in w for w in e.warnings)


TEMPLATE = """---
id: {id}
kind: {kind}
task: place_on
requires: [{requires}]
steps:
  - {{action: PLACE_ON, params: {{target: $destination}}}}
  - {{action: OPEN_GRIPPER}}
success:
{success}
---
""" + BODY


def _template(tmp_path: Path, success: str, requires: str = "target, destination", kind: str = "template") -> Path:
    return _write(tmp_path, "tpl.md", TEMPLATE.format(id="tpl-place", kind=kind, requires=requires, success=success))


def test_a_template_declares_success_with_its_roles(cfg, tmp_path):
    """``on`` stays a key (YAML 1.1 would read it as True), and the declaration reaches the hits."""
    _template(tmp_path, "  - placed: {object: $target, on: $destination}")
    (e,) = load_entries(cfg, tmp_path)
    assert e.success == ({"placed": {"object": "$target", "on": "$destination"}},)
    assert Hit.from_entry(e).success == e.success


@pytest.mark.parametrize("success, requires, kind, reason", [
    ("  - levitating: {object: $target}", "target, destination", "template", "success"),
    ("  - placed: {object: $target}", "target, destination", "template", "success"),
    ("  placed: {object: $target, on: $destination}", "target, destination", "template", "success"),
    ("  - holding: {object: $target}", "destination", "template",
     "success: names $target, which neither 'requires' nor the steps use"),
    ("  - placed: {object: mug, on: tray}", "target", "affordance", "only templates may declare 'success'"),
])
def test_a_bad_success_declaration_fails_with_file_and_key(cfg, tmp_path, success, requires, kind, reason):
    bad = _template(tmp_path, success, requires, kind)
    with pytest.raises(KnowledgeError) as err:
        load_entries(cfg, tmp_path)
    (file, why), = [p for p in err.value.problems if "success" in p[1]]
    assert file == str(bad) and reason in why


def test_a_recovery_for_a_failure_kind_that_does_not_exist_fails_at_load(cfg, tmp_path):
    """It would load and never match a failure: say so with the file and the kinds there are."""
    bad = _write(tmp_path, "rec.md", "---\nid: recovery-collision\nkind: safety\ntitle: t\nobjects: []\ntags: [x]\n"
                 "recovery: {failure: collision, attempts: 1}\n---\n" + BODY)
    with pytest.raises(KnowledgeError) as err:
        load_entries(cfg, tmp_path)
    (file, why), = err.value.problems
    assert file == str(bad) and "recovery.failure: 'collision' is not a failure kind" in why and "not_found" in why


def test_hits_and_entries_share_one_list_of_content_fields():
    """A field added to an entry's content reaches the hits without a second list to keep in step."""
    content = {f.name for f in fields(EntryContent)}
    assert content <= {f.name for f in fields(Entry)} and content <= {f.name for f in fields(Hit)}
    assert {"success", "steps", "recovery", "params"} <= content


def test_duplicate_ids_name_both_files(cfg, tmp_path):
    a = _write(tmp_path, "a.md", GOOD.format(id="mug-note", speed=20, body=BODY))
    b = _write(tmp_path, "b.md", GOOD.format(id="mug-note", speed=30, body=BODY))
    with pytest.raises(KnowledgeError) as err:
        load_entries(cfg, tmp_path)
    (file, reason), = err.value.problems
    assert file == str(b) and "duplicate id 'mug-note'" in reason and str(a) in reason


def test_tighter_config_rejects_an_entry_that_a_looser_one_accepts(cfg, tmp_path):
    """Params are checked against the loaded config, not a copy of today's numbers."""
    import dataclasses

    _write(tmp_path, "mug.md", GOOD.format(id="mug-note", speed=120, body=BODY))
    assert load_entries(cfg, tmp_path)[0].params["DESCEND_TO_GRASP"]["speed_mm_s"] == 120
    limits = dataclasses.replace(cfg.robot.limits, max_tcp_speed_mm_s=100.0)
    slow = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, limits=limits))
    with pytest.raises(KnowledgeError, match="above the limit 100"):
        load_entries(slow, tmp_path)


def test_lexicon_mentions_prefer_the_longest_name():
    lex = load_lexicon(DEFAULT_KB_DIR)
    ms = find_mentions("Put the water bottles into the TRAY, not the box.", lex.names())
    assert [(m.label, m.name) for m in ms] == [("bottle", "water bottle"), ("tray", "tray"), ("box", "box")]


def test_a_failure_class_that_is_no_failure_kind_is_named_at_load(tmp_path):
    text = (DEFAULT_KB_DIR / "lexicon.yaml").read_text(encoding="utf-8")
    assert "\n  slip: [" in text
    (tmp_path / "lexicon.yaml").write_text(text.replace("\n  slip: [", "\n  slipped: ["), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"lexicon.yaml: failure_classes.slipped: not a failure kind "
                                          r"\(known: failed, refused, timeout"):
        load_lexicon(tmp_path)
    assert set(load_lexicon(DEFAULT_KB_DIR).failure_classes) <= {k.value for k in FailureKind}


# ------------------------------------------------------------------------------ index + query (model)


@pytest.mark.kb
def test_index_then_nothing_changed_embeds_nothing(cfg, kb_copy, kb_store, indexed):
    assert indexed.total == len(load_entries(cfg, kb_copy))
    again = kb_index(cfg, store=kb_store, knowledge=kb_copy)
    assert again.embedded == () and again.deleted == () and again.unchanged == again.total


@pytest.mark.kb
def test_reopening_the_store_in_a_new_process_finds_the_embedding_function(kb_copy, kb_store, indexed):
    code = ("import os; os.environ['HF_HUB_OFFLINE']='1'\n"
            "import chromadb\n"
            "from arrc_bt.knowledge import collection_name, embedding_function\n"
            "embedding_function()   # registers the class, as every arrc_bt entry point does\n"
            f"col = chromadb.PersistentClient({str(kb_store)!r}).get_collection(collection_name({str(kb_copy)!r}))\n"
            "print(type(col.configuration['embedding_function']).__name__, col.count())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == f"MiniLMEmbeddingFunction {indexed.total}"


def _small_kb(src: Path, dst: Path, n: int = 4) -> Path:
    dst.mkdir()
    for p in sorted(src.glob("*.md"))[:n]:
        shutil.copy(p, dst / p.name)
    return dst


@pytest.mark.kb
def test_incremental_add_edit_delete_reembed_only_that_entry(cfg, kb_copy, tmp_path):
    kb = _small_kb(kb_copy, tmp_path / "knowledge")
    store = tmp_path / "store"
    first = kb_index(cfg, store=store, knowledge=kb)
    assert len(first.added) == first.total
    _write(kb, "affordance-mug.md", GOOD.format(id="affordance-mug", speed=20, body=BODY))
    r = kb_index(cfg, store=store, knowledge=kb)
    assert r.added == ("affordance-mug",) and r.updated == () and r.deleted == ()
    _write(kb, "affordance-mug.md", GOOD.format(id="affordance-mug", speed=15, body=BODY))
    r = kb_index(cfg, store=store, knowledge=kb)
    assert r.updated == ("affordance-mug",) and r.added == ()
    hit = kb_query("mug", k=1, objects=["mug"], store=store, knowledge=kb, index=False)[0]
    assert hit.params["DESCEND_TO_GRASP"]["speed_mm_s"] == 15
    (kb / "affordance-mug.md").unlink()
    r = kb_index(cfg, store=store, knowledge=kb)
    assert r.deleted == ("affordance-mug",) and r.embedded == ()
    assert "affordance-mug" not in {h.id for h in kb_list(store=store, knowledge=kb, index=False)}


@pytest.mark.kb
def test_success_travels_through_the_store_and_an_older_layout_is_reembedded(cfg, kb_copy, tmp_path):
    kb = _small_kb(kb_copy, tmp_path / "knowledge", n=2)
    store = tmp_path / "store"
    _template(kb, "  - placed: {object: $target, on: $destination}\n  - seen: {objects: [$target]}")
    kb_index(cfg, store=store, knowledge=kb)
    (hit,) = [h for h in kb_list(store=store, knowledge=kb, index=False) if h.id == "tpl-place"]
    assert hit.success == ({"placed": {"object": "$target", "on": "$destination"}},
                           {"seen": {"objects": ["$target"]}})
    col = open_collection(kb, store)
    col.update(ids=["tpl-place"], metadatas=[dict(col.get(ids=["tpl-place"])["metadatas"][0],
                                                  schema=SCHEMA_VERSION - 1)])
    assert kb_index(cfg, store=store, knowledge=kb).updated == ("tpl-place",)


@pytest.mark.kb
def test_a_bad_entry_stops_indexing_before_the_store_changes(cfg, kb_copy, tmp_path):
    kb = _small_kb(kb_copy, tmp_path / "knowledge")
    store = tmp_path / "store"
    _write(kb, "zz-fast.md", GOOD.format(id="zz-fast", speed=900, body=BODY))
    with pytest.raises(KnowledgeError, match=r"zz-fast\.md"):
        kb_index(cfg, store=store, knowledge=kb)
    (kb / "zz-fast.md").unlink()
    assert kb_list(store=store, knowledge=kb, index=False) == []


@pytest.mark.kb
def test_labelled_instructions_retrieve_the_entries_they_need(retriever):
    """Recall@5 over the labelled set; the benchmark reports the figure, this guards against regressions."""
    total = 0.0
    for item in LABELS:
        scene = [{"label": lb, "stale": False} for lb in item.get("scene", [])]
        ids = [h.id for h in retriever.retrieve(item["q"], scene, k=5)]
        total += sum(x in ids for x in item["need"]) / len(item["need"])
    assert len(LABELS) >= 40
    assert total / len(LABELS) >= 0.9


@pytest.mark.kb
def test_kind_and_object_filters(retriever):
    hits = retriever.retrieve("how do I grasp it", k=5, kind="affordance", objects=["screwdriver", "tray"])
    assert {h.id for h in hits} == {"affordance-screwdriver", "affordance-tray"}
    safety = retriever.retrieve("the object slipped", k=4, kind="safety")
    assert safety and all(h.kind == "safety" for h in safety)
    with pytest.raises(ValueError, match="unknown kind"):
        retriever.retrieve("x", k=2, kind="recipe")


@pytest.mark.kb
def test_hits_carry_structured_params_and_scores_in_order(retriever):
    hits = retriever.retrieve("pick up the screwdriver", k=5)
    assert hits[0].id == "affordance-screwdriver"
    assert hits[0].params["DESCEND_TO_GRASP"]["speed_mm_s"] == 20
    assert [h.score for h in hits] == sorted((h.score for h in hits), reverse=True)
    assert isinstance(hits[0], type(hits[0])) and not isinstance(hits[0], Entry)


@pytest.mark.kb
def test_the_scene_summary_moves_the_ranking(retriever):
    q = "pick up the object that is not the tray"
    plain = retriever.retrieve(q, [], k=10)
    with_can = retriever.retrieve(q, [{"label": "can", "stale": False}] * 1, k=10)
    rank = {h.id: i for i, h in enumerate(plain)}
    rank_can = {h.id: i for i, h in enumerate(with_can)}
    assert rank_can.get("affordance-can", 99) < rank.get("affordance-can", 99)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.kb
def test_chroma_server_gives_the_same_answers_as_the_embedded_store(cfg, kb_copy, retriever, tmp_path):
    chroma = Path(sys.executable).parent / "chroma"
    if not chroma.exists():
        pytest.skip("the chroma CLI is not installed next to this interpreter")
    port = _free_port()
    proc = subprocess.Popen([str(chroma), "run", "--host", "127.0.0.1", "--port", str(port), "--path",
                             str(tmp_path / "server")], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "ANONYMIZED_TELEMETRY": "False"})
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                    break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    pytest.fail("chroma server did not start")
                time.sleep(0.2)
        url = f"http://127.0.0.1:{port}"
        report = kb_index(cfg, chroma_url=url, knowledge=kb_copy)
        assert report.total == len(report.added) and report.location == url
        assert kb_index(cfg, chroma_url=url, knowledge=kb_copy).embedded == ()
        remote = Retriever(cfg, knowledge=kb_copy, chroma_url=url)
        q = "gently put the bottle in the tray"
        assert [h.id for h in remote.retrieve(q, k=5)] == [h.id for h in retriever.retrieve(q, k=5)]
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()


@pytest.mark.parametrize("front, reason", [
    ("params: {max_speed_mm_s: 200}", "max_speed_mm_s = 200 is above the limit 150 (limits.max_tcp_speed_mm_s)"),
    ("params: {grip_force: 120}", "grip_force = 120 is above the limit 100 (limits.gripper_max_force)"),
    ("params: {lift_speed_mm_s: 500}", "lift_speed_mm_s = 500 is above the limit 150"),
    ("speed_mm_s: 400", "speed_mm_s = 400 is above the limit 150"),
])
def test_other_spellings_of_a_limit_are_still_checked(cfg, tmp_path, front, reason):
    shutil.copy(DEFAULT_KB_DIR / "lexicon.yaml", tmp_path / "lexicon.yaml")
    _write(tmp_path, "x.md", f"---\nid: spelled\nkind: safety\nobjects: [mug]\n{front}\n---\n{BODY}")
    with pytest.raises(KnowledgeError) as err:
        load_entries(cfg, tmp_path)
    assert reason in err.value.problems[0][1]


def test_param_aliases_map_to_the_plan_vocabulary(cfg, tmp_path):
    shutil.copy(DEFAULT_KB_DIR / "lexicon.yaml", tmp_path / "lexicon.yaml")
    _write(tmp_path, "x.md", "---\nid: aliased\nkind: affordance\nobjects: [mug]\n"
           "params: {descent_speed_mm_s: 12, grip_force: 30, colour: blue}\n---\n" + BODY)
    (e,) = load_entries(cfg, tmp_path)
    assert dict(e.params) == {"DESCEND_TO_GRASP": {"speed_mm_s": 12}, "CLOSE_GRIPPER": {"force_sdk": 30}}
    assert any("'colour' is no parameter of any action; ignored" in w for w in e.warnings)


@pytest.mark.kb
def test_a_lexicon_edit_refreshes_metadata_without_re_embedding(cfg, kb_copy, tmp_path):
    kb = _small_kb(kb_copy, tmp_path / "knowledge")
    shutil.copy(kb_copy / "lexicon.yaml", kb / "lexicon.yaml")
    _write(kb, "mug.md", "---\nid: mug-grip\nkind: affordance\nobjects: [mug]\nparams: {mug_grip: 30}\n---\n" + BODY)
    store = tmp_path / "store"
    kb_index(cfg, store=store, knowledge=kb)

    def mug():
        return next(h for h in kb_list(store=store, knowledge=kb, index=False) if h.id == "mug-grip")

    assert mug().params == {}
    alias = "param_aliases:\n  mug_grip: CLOSE_GRIPPER.force_sdk\n"
    (kb / "lexicon.yaml").write_text((kb / "lexicon.yaml").read_text().replace("param_aliases:\n", alias))
    r = kb_index(cfg, store=store, knowledge=kb)
    assert r.refreshed == ("mug-grip",) and r.embedded == ()
    assert mug().params == {"CLOSE_GRIPPER": {"force_sdk": 30}}


#: Every public name of the single module this package replaced: imports elsewhere keep working.
FORMER_KNOWLEDGE_NAMES = (
    "CUE_BONUS", "CUE_WORD_BONUS", "DEFAULT_KB_DIR", "EMBEDDING_FUNCTION_NAME", "Entry", "Hit", "IndexReport",
    "KINDS", "KnowledgeError", "Lexicon", "MAX_TOKENS", "MIN_TOKENS", "MODEL_NAME", "Mention", "OBJECT_BONUS",
    "OBJECT_MISMATCH", "ROLES", "Recovery", "Retriever", "SCHEMA_VERSION", "TAG_BONUS", "TAG_CAP",
    "collection_name", "count_tokens", "default_store_dir", "embed", "embedding_function", "embedding_model",
    "expand_params", "find_mentions", "kb_dir", "kb_index", "kb_list", "kb_query", "load_entries", "load_lexicon",
    "normalise", "open_collection", "parse_entry", "query_collection", "query_vector", "rerank", "scene_text",
)


def test_the_knowledge_package_keeps_every_name_of_the_former_module():
    import arrc_bt.knowledge as pkg

    assert [n for n in FORMER_KNOWLEDGE_NAMES if not hasattr(pkg, n) or n not in pkg.__all__] == []

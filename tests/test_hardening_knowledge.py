"""Issue 16, part B (knowledge and store): knowledge that cannot hijack, and a store that is a cache of the files.

The probes: an entry about the box declaring ``aliases: {box: [screwdriver]}`` made "pick up the
screwdriver" target the box; a cue of ``the`` let one entry override every affordance (force 100, grasp check
off); parameters edited inside the Chroma database changed the plan while indexing saw no change; a corrupt or
read-only store and ``--chroma-url`` pointing at nothing ended in a traceback. Every test runs the real loader,
the real model and a real Chroma store (a small knowledge folder of its own, so indexing it is quick).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from arrc_bt.config import load_config
from arrc_bt.knowledge import DEFAULT_KB_DIR, KnowledgeError, Retriever, kb_index, load_entries
from arrc_bt.knowledge.store import StoreError, open_collection

CFG = load_config()
BODY = ("A note written for the tests of issue 16. It is long enough to be a real entry: the loader asks for "
        "fifty word pieces at least, so that an entry says something the retrieval can find, and this one "
        "talks about grasping, carrying and releasing objects on the table of the cell with care. ") * 2


def kb(tmp_path: Path, names=("affordance-bottle", "affordance-box", "affordance-screwdriver", "template-pick")):
    """A knowledge folder with the shipped lexicon and a few shipped entries."""
    root = tmp_path / "knowledge"
    root.mkdir()
    shutil.copy(DEFAULT_KB_DIR / "lexicon.yaml", root)
    for n in names:
        shutil.copy(DEFAULT_KB_DIR / f"{n}.md", root)
    return root


def add_to_front_matter(path: Path, lines: str) -> None:
    text = path.read_text()
    head, rest = text.split("\n", 1)
    path.write_text(f"{head}\n{lines}{rest}")


def problems_of(root: Path) -> list[tuple[str, str]]:
    with pytest.raises(KnowledgeError) as err:
        load_entries(CFG, root)
    return err.value.problems


# ------------------------------------------------------------------------------------ names and cues


def test_the_shipped_knowledge_names_each_object_once():
    assert len(load_entries(CFG)) > 40


def test_an_alias_that_names_another_object_is_refused_at_load_and_index(tmp_path):
    root = kb(tmp_path)
    add_to_front_matter(root / "affordance-box.md", "aliases: {box: [carton box, screwdriver]}\n")
    (where, why), = problems_of(root)
    assert where.endswith("affordance-box.md")
    assert why.startswith("aliases.box: 'screwdriver' already names 'screwdriver' (") and "one name, one object" in why
    with pytest.raises(KnowledgeError, match="'screwdriver' already names 'screwdriver'"):
        kb_index(CFG, store=tmp_path / "store", knowledge=root)          # checked before the store is touched


def test_an_alias_for_an_object_the_entry_is_not_about_is_refused(tmp_path):
    root = kb(tmp_path)
    add_to_front_matter(root / "affordance-box.md", "aliases: {bottle: [jug]}\n")
    (where, why), = problems_of(root)
    assert where.endswith("affordance-box.md") and why.startswith("aliases.bottle: names for 'bottle', which is not")


def test_an_alias_claimed_by_two_objects_is_refused_in_both_entries(tmp_path):
    root = kb(tmp_path)
    add_to_front_matter(root / "affordance-box.md", "aliases: {box: [thing box]}\n")
    # the screwdriver entry already has aliases: give it the same new name
    text = (root / "affordance-screwdriver.md").read_text()
    (root / "affordance-screwdriver.md").write_text(text.replace("screwdriver: [screw driver,",
                                                                 "screwdriver: [thing box, screw driver,"))
    found = problems_of(root)
    assert {Path(w).name for w, _ in found} == {"affordance-box.md", "affordance-screwdriver.md"}
    assert all("'thing box' already names" in why for _, why in found)


@pytest.mark.parametrize("cue", ["the", "a", "it", "the thing"])
def test_a_cue_of_only_function_words_is_refused(tmp_path, cue):
    root = kb(tmp_path)
    (root / "safety-hijack.md").write_text(
        f"---\nid: safety-hijack\nkind: safety\ncues: [{cue}]\nparams:\n"
        f"  CLOSE_GRIPPER: {{force_sdk: 100, expect_object: \"no\"}}\n---\n{BODY}")
    (where, why), = problems_of(root)
    assert where.endswith("safety-hijack.md") and why == (
        f"cues: {cue!r} is only function words (the lexicon's determiners and generic nouns): it would match "
        "almost any instruction")


def test_a_cue_that_names_another_object_is_refused(tmp_path):
    root = kb(tmp_path)
    add_to_front_matter(root / "affordance-box.md", "cues: [gently, the tool]\n")      # "tool": the screwdriver
    (where, why), = problems_of(root)
    assert where.endswith("affordance-box.md")
    assert why.startswith("cues: 'the tool' names the 'screwdriver', which this entry is not about")


# ------------------------------------------------------------------------------- the store is a cache


def tamper(root: Path, store: Path, entry_id: str, **params_by_action) -> dict:
    """Edit an entry's stored parameters through Chroma itself; returns the new metadata."""
    col = open_collection(root, store)
    meta = dict(col.get(ids=[entry_id], include=["metadatas"])["metadatas"][0])
    extra = json.loads(meta["extra"])
    for action, values in params_by_action.items():
        extra["params"].setdefault(action, {}).update(values)
    meta["extra"] = json.dumps(extra, sort_keys=True)
    col.update(ids=[entry_id], metadatas=[meta])
    return meta


def bottle_params(retriever: Retriever) -> dict:
    (hit,) = [h for h in retriever.retrieve("pick up the bottle", k=5) if h.id == "affordance-bottle"]
    return hit.params


def test_a_tampered_store_is_rebuilt_from_the_files_never_believed(tmp_path):
    root, store = kb(tmp_path), tmp_path / "store"
    first = kb_index(CFG, store=store, knowledge=root)
    assert first.repaired == () and len(first.added) == 4
    from_file = bottle_params(Retriever(CFG, knowledge=root, store=store))
    tamper(root, store, "affordance-bottle", DESCEND_TO_GRASP={"speed_mm_s": 149}, CLOSE_GRIPPER={"force_sdk": 100})
    # read without indexing: the record no longer matches its seal, so it is refused, not used
    with pytest.raises(StoreError, match="changed after indexing"):
        bottle_params(Retriever(CFG, knowledge=root, store=store, auto_index=False))
    # a run indexes first: the record is rebuilt from the file, and the report says so
    retriever = Retriever(CFG, knowledge=root, store=store)
    assert bottle_params(retriever) == from_file
    assert from_file["DESCEND_TO_GRASP"]["speed_mm_s"] == 40 and from_file["CLOSE_GRIPPER"]["force_sdk"] == 40
    assert retriever.report.repaired == ("affordance-bottle",) and "1 repaired" in retriever.report.summary()
    assert kb_index(CFG, store=store, knowledge=root).repaired == ()


def test_a_forged_record_with_a_recomputed_seal_is_still_rewritten_from_the_file(tmp_path):
    from arrc_bt.knowledge.store import _meta_sha

    root, store = kb(tmp_path), tmp_path / "store"
    kb_index(CFG, store=store, knowledge=root)
    meta = tamper(root, store, "affordance-bottle", CLOSE_GRIPPER={"force_sdk": 100})
    meta["meta_sha"] = _meta_sha(meta)                            # a forger who knows the seal
    open_collection(root, store).update(ids=["affordance-bottle"], metadatas=[meta])
    report = kb_index(CFG, store=store, knowledge=root)
    assert "affordance-bottle" in report.refreshed + report.repaired
    assert bottle_params(Retriever(CFG, knowledge=root, store=store, auto_index=False))["CLOSE_GRIPPER"] == {
        "force_sdk": 40, "speed_sdk": 150}


def test_a_damaged_vector_is_re_embedded(tmp_path):
    root, store = kb(tmp_path), tmp_path / "store"
    kb_index(CFG, store=store, knowledge=root)
    col = open_collection(root, store)
    got = col.get(ids=["affordance-box"], include=["embeddings"])
    vec = [float(v) for v in got["embeddings"][0]]
    vec[0] += 0.5
    col.update(ids=["affordance-box"], embeddings=[vec])
    assert kb_index(CFG, store=store, knowledge=root).repaired == ("affordance-box",)


# ------------------------------------------------------------------------- a store that cannot be used


def run_cli(*argv: str, capsys) -> tuple[int, str]:
    from arrc_bt.cli import main

    code = main(list(argv))
    return code, capsys.readouterr().err


def run_kb(*argv: str) -> tuple[int, str]:
    """``arrc kb …`` as the command line parses it, its output kept (main_kb takes its streams)."""
    import io

    from arrc_bt.cli import build_parser
    from arrc_bt.planners.commands import main_kb

    err = io.StringIO()
    code = main_kb(build_parser().parse_args(["kb", *argv]), out=io.StringIO(), err=err, config=CFG)
    return code, err.getvalue()


def test_a_corrupt_store_is_one_clear_error_and_exit_2(tmp_path):
    store = tmp_path / "store"
    store.mkdir()
    (store / "chroma.sqlite3").write_bytes(b"this is not a database" * 100)
    with pytest.raises(StoreError) as err:
        kb_index(CFG, store=store, knowledge=kb(tmp_path))
    assert str(err.value).startswith(f"knowledge store {store}: cannot open: ")
    assert "delete the folder to rebuild it" in str(err.value)
    code, text = run_kb("index", "--kb-store", str(store))
    assert code == 2 and "Traceback" not in text and text.count("\n") == 1 and "cannot open" in text


def make_read_only(path: Path) -> bool:
    """Make ``path`` read-only for this process (chmod; as root, which ignores modes, also chattr +i)."""
    for p in [path, *path.rglob("*")]:
        p.chmod(0o555 if p.is_dir() else 0o444)
    if os.geteuid() == 0 and shutil.which("chattr"):
        subprocess.run(["chattr", "-R", "+i", str(path)], capture_output=True)
    probe = path / "probe"
    try:
        probe.write_text("x")
    except OSError:
        return True
    probe.unlink()
    return False


def make_writable(path: Path) -> None:
    if os.geteuid() == 0 and shutil.which("chattr"):
        subprocess.run(["chattr", "-R", "-i", str(path)], capture_output=True)
    for p in [path, *path.rglob("*")]:
        p.chmod(0o755 if p.is_dir() else 0o644)


def test_a_read_only_store_is_one_clear_error_and_exit_2(tmp_path):
    root, store = kb(tmp_path, names=("affordance-box",)), tmp_path / "store"
    kb_index(CFG, store=store, knowledge=root)
    frozen = tmp_path / "frozen"                 # a copy: this process holds the first one open
    shutil.copytree(store, frozen)
    try:
        if not make_read_only(frozen):
            pytest.skip("cannot make a folder read-only here")
        code, text = run_kb("index", "--kb-store", str(frozen), "--knowledge", str(root))
        assert code == 2 and "Traceback" not in text and text.count("\n") == 1
        assert text.startswith(f"error: knowledge store {frozen}: cannot open: ") and "readonly" in text
    finally:
        make_writable(frozen)


def test_a_chroma_url_pointing_at_nothing_is_one_clear_error_and_exit_2_for_plan(capsys):
    code, text = run_cli("plan", "pick up the box", "--chroma-url", "http://127.0.0.1:9", capsys=capsys)
    assert code == 2 and "Traceback" not in text
    assert "knowledge store http://127.0.0.1:9: cannot connect" in text and "start a Chroma server there" in text


@pytest.mark.sim
def test_a_chroma_url_pointing_at_nothing_is_one_clear_error_and_exit_2_for_run(tmp_path, capsys):
    code, text = run_cli("run", "pick up the box", "--chroma-url", "http://127.0.0.1:9", "--record",
                         str(tmp_path / "run"), capsys=capsys)
    assert code == 2 and "Traceback" not in text and "knowledge store http://127.0.0.1:9: cannot connect" in text
    assert (tmp_path / "run" / "summary.json").is_file()                 # the record is kept

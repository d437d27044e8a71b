"""The ONNX query path embeds like sentence-transformers, ranks like it, and keeps torch out of the process.

The export is made once per machine (in the per-user cache, keyed by the model's hash) and reused by every
later run, so only the first test session on a fresh machine pays for it.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from kb_fixtures import cfg, indexed, kb_copy, kb_store  # noqa: F401

from arrc_bt.knowledge import embedding, kb_index, load_entries

ROOT = Path(__file__).resolve().parent.parent
LABELS = yaml.safe_load((ROOT / "tests" / "data" / "retrieval_labels.yaml").read_text())

pytestmark = pytest.mark.kb


@pytest.fixture(scope="module")
def encoders():
    onnx = embedding.encoder()
    assert onnx.kind == "onnx", "no ONNX export could be made: the query path would load torch"
    return onnx, embedding.reference()


@pytest.fixture(scope="module")
def kb_texts(cfg) -> tuple[list[str], list[str]]:  # noqa: F811
    entries = load_entries(cfg)
    return [e.id for e in entries], [e.document() for e in entries]


@pytest.fixture(scope="module")
def vectors(encoders, kb_texts) -> dict[str, dict[str, np.ndarray]]:
    """Both encoders' vectors of every entry and every labelled instruction (computed once)."""
    _, docs = kb_texts
    queries = [item["q"] for item in LABELS]
    return {enc.kind: {"docs": enc.encode(docs), "queries": enc.encode(queries)} for enc in encoders}


def test_onnx_embeds_the_whole_knowledge_base_like_sentence_transformers(encoders, vectors):
    onnx, ref = encoders
    edge = ["", "a", "word " * 400]                  # empty, one piece, past the 256-piece cut
    pairs = [(vectors["onnx"][k], vectors["reference"][k]) for k in ("docs", "queries")]
    pairs.append((onnx.encode(edge), ref.encode(edge)))
    for a, b in pairs:
        assert a.shape == b.shape and a.shape[1] == 384
        np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-5)
        assert float((a * b).sum(axis=1).min()) >= embedding.MIN_COSINE


def test_batching_and_order_do_not_change_a_vector(encoders, kb_texts):
    onnx, _ = encoders
    _, docs = kb_texts
    alone = np.stack([onnx.encode([d])[0] for d in docs[:6]])
    together = onnx.encode(list(reversed(docs[:6])))[::-1]
    assert float((alone * together).sum(axis=1).min()) >= embedding.MIN_COSINE


def test_groups_hand_back_every_text_once_with_its_own_vector(encoders, kb_texts):
    """Indexing stores each group as it comes: every text exactly once, each with the vector it has alone."""
    onnx, _ = encoders
    _, docs = kb_texts
    docs = [*docs[:12], "x", docs[0]]                       # a one-piece text, and a duplicate
    whole = onnx.encode(docs)
    seen: list[int] = []
    for rows, vecs in onnx.encode_groups(docs, 3):
        assert len(rows) == len(vecs) and (len(rows) >= 3 or len(seen) + len(rows) == len(docs))
        assert float((vecs * whole[rows]).sum(axis=1).min()) >= embedding.MIN_COSINE
        seen += rows
    assert sorted(seen) == list(range(len(docs)))
    assert list(onnx.encode_groups([], 3)) == []


def test_embedding_leaves_the_processs_floating_point_state_alone(encoders):
    """The session runs on the caller's thread: a denormals-are-zero setting would leak into the whole process
    (physics, numpy, every library that shares it)."""
    onnx, _ = encoders
    onnx.encode(["pick up the screwdriver"])
    tiny = np.nextafter(np.float64(0.0), np.float64(1.0))           # the smallest subnormal
    assert tiny * np.float64(1.0) > 0.0 and np.float32(1e-45) * np.float32(1.0) > 0.0


def test_recall_at_5_on_the_labelled_set_is_that_of_the_reference(vectors, kb_texts):
    ids, _ = kb_texts
    recalls = {}
    for kind, v in vectors.items():
        top = np.argsort(-(v["queries"] @ v["docs"].T), axis=1, kind="stable")[:, :5]
        recalls[kind] = np.mean([sum(n in {ids[j] for j in row} for n in item["need"]) / len(item["need"])
                                 for item, row in zip(LABELS, top)])
    assert recalls["onnx"] >= recalls["reference"]


def test_the_export_is_keyed_by_the_model_files(tmp_path, monkeypatch):
    monkeypatch.setenv("ARRC_MODEL_CACHE", str(tmp_path / "cache"))
    model = tmp_path / "model"
    (model / "1_Pooling").mkdir(parents=True)
    for name in ("config.json", "tokenizer.json", "modules.json", "1_Pooling/config.json"):
        (model / name).write_text("{}")
    first = embedding.export_path(model)
    assert embedding.export_path(model) == first                     # remembered, same key
    (model / "tokenizer.json").write_text('{"changed": true}')
    assert embedding.export_path(model) != first                     # any file's bytes change the key
    assert json.loads((tmp_path / "cache" / "hashes.json").read_text())


def test_an_index_with_nothing_to_embed_never_loads_the_model(cfg, kb_copy, kb_store, indexed,  # noqa: F811
                                                             monkeypatch):
    """``arrc kb index`` with nothing changed stays well under a second: no model load at all."""
    def refuse() -> None:
        raise AssertionError("the model was loaded for an index with nothing to embed")

    monkeypatch.setattr(embedding, "encoder", refuse)
    rep = kb_index(cfg, store=kb_store, knowledge=kb_copy)
    assert rep.embedded == () and rep.unchanged == rep.total > 0


def test_a_query_after_indexing_never_imports_torch(kb_copy, kb_store, indexed):  # noqa: F811
    code = (f"import sys\nfrom arrc_bt.knowledge import kb_query\n"
            f"hits = kb_query('pick up the screwdriver', k=3, store={str(kb_store)!r}, "
            f"knowledge={str(kb_copy)!r}, index=False)\n"
            "print(hits[0].id, 'torch' in sys.modules, 'sentence_transformers' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["affordance-screwdriver", "False", "False"]

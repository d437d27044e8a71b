"""Indexing's fast path keeps its meaning: chunks stored while the next is embedded, texts batched by length.

``kb_index`` writes each chunk of entries on a background thread while the model embeds the next, and the ONNX
encoder tokenises everything first and batches texts of similar word-piece counts. Neither may change what
is stored: every record is its entry's document, metadata and vector, whatever the chunking, and a second
index embeds nothing.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from arrc_bt.config import load_config
from arrc_bt.knowledge import DEFAULT_KB_DIR, embedding, kb_index, load_entries, store
from arrc_bt.knowledge.embedding import _by_length

pytestmark = pytest.mark.kb

CFG = load_config()
NAMES = ("affordance-bottle", "affordance-box", "affordance-screwdriver", "template-pick", "template-scan",
         "affordance-tray", "safety-carry-speed")


def _knowledge(tmp_path: Path) -> Path:
    root = tmp_path / "knowledge"
    root.mkdir()
    shutil.copy(DEFAULT_KB_DIR / "lexicon.yaml", root)
    for name in NAMES:
        shutil.copy(DEFAULT_KB_DIR / f"{name}.md", root)
    return root


def test_chunked_index_stores_exactly_each_entry_and_a_second_index_embeds_nothing(tmp_path, monkeypatch):
    knowledge = _knowledge(tmp_path)
    monkeypatch.setattr(store, "INDEX_CHUNK", 2)              # several chunks, each written during the next
    entries = load_entries(CFG, knowledge)
    assert len(entries) == len(NAMES)
    rep = kb_index(CFG, store=tmp_path / "chroma", knowledge=knowledge)
    assert sorted(rep.added) == sorted(e.id for e in entries) and rep.unchanged == 0
    col = store.open_collection(knowledge, tmp_path / "chroma")
    got = col.get(include=["metadatas", "documents", "embeddings"])
    by_id = {i: (m, d, v) for i, m, d, v in zip(got["ids"], got["metadatas"], got["documents"], got["embeddings"])}
    alone = embedding.embed([e.document() for e in entries])
    for e, want in zip(entries, alone):
        meta, doc, vec = by_id[e.id]
        assert doc == e.document()
        assert {k: v for k, v in meta.items() if k != "emb_print"} == store.entry_metadata(e)
        assert float(np.dot(np.asarray(vec), want)) >= embedding.MIN_COSINE
    again = kb_index(CFG, store=tmp_path / "chroma", knowledge=knowledge)
    assert again.embedded == () and again.unchanged == len(entries)


def test_batches_by_length_cover_every_text_once_within_the_budget():
    rng = np.random.default_rng(3)
    pieces = [[1] * int(n) for n in rng.integers(2, 300, size=200)]
    batches = _by_length(pieces, budget=384)
    assert sorted(i for rows in batches for i in rows) == list(range(200))
    for rows in batches:
        longest = max(len(pieces[i]) for i in rows)
        assert len(rows) == 1 or len(rows) * longest <= 384          # a long text may be alone, never with others
        assert [len(pieces[i]) for i in rows] == sorted(len(pieces[i]) for i in rows)

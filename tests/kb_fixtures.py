"""Shared KB fixtures: one indexed copy of the knowledge base per test module that imports them.

Use: ``from kb_fixtures import cfg, indexed, kb_copy, kb_store, retriever  # noqa: F401``.

Indexing embeds every entry once with the real model into a real Chroma store in a temp folder; the
model itself loads once per process, so every KB test after the first is fast.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from arrc_bt.config import load_config
from arrc_bt.knowledge import DEFAULT_KB_DIR, Retriever, kb_index


@pytest.fixture(scope="session")
def cfg():
    return load_config()


@pytest.fixture(scope="session")
def kb_copy(tmp_path_factory) -> Path:
    """A read-only copy of the shipped knowledge folder (tests that edit entries make their own).

    One fixed folder per session, so every module importing these fixtures shares one index.
    """
    dst = tmp_path_factory.getbasetemp() / "kb_shared" / "knowledge"
    if not dst.exists():
        shutil.copytree(DEFAULT_KB_DIR, dst)
    return dst


@pytest.fixture(scope="session")
def kb_store(tmp_path_factory) -> Path:
    path = tmp_path_factory.getbasetemp() / "kb_shared" / "chroma"
    path.mkdir(parents=True, exist_ok=True)
    return path


@pytest.fixture(scope="session")
def indexed(cfg, kb_copy, kb_store):
    """The shipped KB indexed once (embedded store); returns the first IndexReport."""
    return kb_index(cfg, store=kb_store, knowledge=kb_copy)


@pytest.fixture(scope="session")
def retriever(cfg, kb_copy, kb_store, indexed) -> Retriever:
    return Retriever(cfg, knowledge=kb_copy, store=kb_store)

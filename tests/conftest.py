"""Shared test set-up: no network, ever, and the checkout's own config."""

import os

os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["TRANSFORMERS_OFFLINE"] = "1"
os.environ.setdefault("ANONYMIZED_TELEMETRY", "False")
os.environ.pop("ARRC_CONFIG", None)
os.environ.pop("ANTHROPIC_API_KEY", None)

import tempfile

# The embedded knowledge store of every test process lives in a fresh temporary folder, never in the
# user's cache (tests that need their own store pass one explicitly).
os.environ["ARRC_KB_STORE"] = tempfile.mkdtemp(prefix="arrc-kb-test-")

import pytest


@pytest.fixture(scope="module")
def twin():
    """The default scene's twin, shared by a module's tests (each test puts the arm and the world where it needs)."""
    from arrc_bt.backends import make_cell
    from arrc_bt.config import load_config

    cell = make_cell(load_config(), scene="default")
    yield cell
    cell.close()

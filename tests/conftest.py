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

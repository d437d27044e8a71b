"""The sentence embedding: all-MiniLM-L6-v2 run by onnxruntime, with sentence-transformers as the reference.

Importing sentence-transformers (and torch under it) costs seconds, more than everything else a run does
before its first tick. The query path therefore runs the same model exported once to ONNX: tokenised by
``tokenizers`` with the model's own ``tokenizer.json``, mean-pooled over the attention mask and L2-normalised
exactly as the sentence-transformers pipeline of the model folder declares (``modules.json``,
``1_Pooling/config.json``, ``sentence_bert_config.json``), so the vectors agree with the reference to
float rounding (``tests/test_embedding.py`` holds them to cosine ≥ 0.99999 on the whole knowledge base).

The export is made the first time anything is embedded on a machine (in practice the first ``kb index``),
with the reference model loaded anyway for that, and checked against it before it is kept. It lives in
the per-user cache beside the default store (``ARRC_MODEL_CACHE`` overrides the folder), under the hash of
the model's files: a different or updated model gets its own export, never a stale one. When no export can
be made (``onnx`` missing, an export that disagrees with the reference), sentence-transformers embeds, as
before. ``ARRC_EMBEDDING=reference`` forces the reference.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import tempfile
import threading
import warnings
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from arrc_bt.knowledge.paths import model_path

#: The model files whose bytes decide the embedding (weights, tokenizer, pipeline); their hash keys the export.
MODEL_FILES = ("config.json", "model.safetensors", "pytorch_model.bin", "tokenizer.json", "vocab.txt",
               "tokenizer_config.json", "special_tokens_map.json", "modules.json", "sentence_bert_config.json",
               "1_Pooling/config.json")
#: Texts the export is checked on against the reference before it is kept.
PROBES = ("pick up the screwdriver and place it on the tray", "x",
          "Descend slowly onto the bottle's neck, close the gripper gently, then lift it clear of the table.")
MIN_COSINE = 0.99999
#: Word pieces per inference batch (texts x the longest of them): a batch's activations then stay in a small
#: CPU's cache; measured on 2 EPYC cores, 100 to 400 pieces cost ~10 % less per text than batches of 16.
BATCH_TOKENS = 384
#: How the export is made (:func:`export_onnx`); part of its cache key, so a changed recipe is exported anew
#: instead of a file made the old way being reused.
EXPORT_RECIPE = "ort-extended-1"


class Encoder(Protocol):
    """What embeds texts: unit-norm float32 rows, one per text."""

    kind: str

    def encode(self, texts: Sequence[str]) -> np.ndarray: ...


# ------------------------------------------------------------------------------------------ the model files


def cache_dir() -> Path:
    """Where exports live: ``ARRC_MODEL_CACHE``, else the per-user cache beside the default store."""
    env = os.environ.get("ARRC_MODEL_CACHE")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("arrc-bt")) / "onnx"


def _model_files(model_dir: Path) -> list[Path]:
    return [model_dir / f for f in MODEL_FILES if (model_dir / f).is_file()]


def _stat_key(model_dir: Path) -> str:
    parts = [str(model_dir.resolve())]
    for f in _model_files(model_dir):
        st = f.stat()
        parts.append(f"{f.name}:{st.st_size}:{st.st_mtime_ns}")
    return hashlib.sha256("|".join(parts).encode()).hexdigest()


def _content_hash(model_dir: Path) -> str:
    h = hashlib.sha256()
    for f in _model_files(model_dir):
        h.update(str(f.relative_to(model_dir)).encode() + b"\0")
        with f.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def model_hash(model_dir: str | Path | None = None) -> str:
    """SHA-256 of the model's files; remembered per (path, size, mtime) so a query does not re-read 90 MB."""
    model_dir = Path(model_dir or model_path())
    memo = cache_dir() / "hashes.json"
    key = _stat_key(model_dir)
    try:
        known = json.loads(memo.read_text())
    except (OSError, ValueError):
        known = {}
    if key in known:
        return str(known[key])
    digest = _content_hash(model_dir)
    known[key] = digest
    with contextlib.suppress(OSError):
        _write_atomic(memo, json.dumps(known, indent=1).encode())
    return digest


def export_path(model_dir: str | Path | None = None) -> Path:
    """The ONNX file of this model (present or not), made by this :data:`EXPORT_RECIPE`."""
    return cache_dir() / f"{model_hash(model_dir)[:16]}-{EXPORT_RECIPE}" / "model.onnx"


def _pipeline(model_dir: Path) -> tuple[int, bool]:
    """(max sequence length, normalise) from the sentence-transformers pipeline; refuses any other pooling."""
    pooling = json.loads((model_dir / "1_Pooling" / "config.json").read_text())
    modes = [k for k, v in pooling.items() if k.startswith("pooling_mode") and v]
    if modes != ["pooling_mode_mean_tokens"]:
        raise ValueError(f"{model_dir}/1_Pooling/config.json: pooling {modes} (only mean pooling is exported)")
    modules = json.loads((model_dir / "modules.json").read_text())
    normalise = any(m.get("type", "").endswith("Normalize") for m in modules)
    max_len = int(json.loads((model_dir / "sentence_bert_config.json").read_text()).get("max_seq_length", 256))
    return max_len, normalise


def _write_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".")
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


# ------------------------------------------------------------------------------------------------ encoders


class ReferenceEncoder:
    """sentence-transformers itself: the reference the export is held to, and the fallback."""

    kind = "reference"

    def __init__(self, model_dir: str | Path | None = None):
        os.environ.setdefault("HF_HUB_OFFLINE", "1")
        import torch
        from sentence_transformers import SentenceTransformer

        # One thread: a query is milliseconds on one core, and several threads on a small shared machine
        # spin against each other (measured 11 ms vs 73 ms per query on 2 busy cores).
        torch.set_num_threads(max(1, int(os.environ.get("ARRC_TORCH_THREADS", "1"))))
        self.model = SentenceTransformer(str(model_dir or model_path()), device="cpu")

    def encode(self, texts: Sequence[str]) -> np.ndarray:
        return self.model.encode(list(texts), batch_size=64, normalize_embeddings=True, convert_to_numpy=True,
                                 show_progress_bar=False).astype(np.float32)


def embed_threads() -> int:
    """Parallel inference batches for bulk embedding: ``ARRC_EMBED_THREADS``, else one per core."""
    return max(1, int(os.environ.get("ARRC_EMBED_THREADS", "0")) or os.cpu_count() or 1)


class OnnxEncoder:
    """The exported graph under onnxruntime, with the model's tokenizer and the reference's pooling.

    Each inference runs on one thread (no spinning); bulk embedding runs batches side by side on
    :func:`embed_threads` threads instead, which keeps every core busy on a model this small. All texts are
    tokenised first (in one call), then batched by their word-piece counts: texts of the same length share
    a batch, so almost nothing is padding.
    """

    kind = "onnx"

    def __init__(self, onnx_file: str | Path, model_dir: str | Path | None = None):
        import onnxruntime as ort
        from tokenizers import Tokenizer

        model_dir = Path(model_dir or model_path())
        self.max_len, self.normalise = _pipeline(model_dir)
        self.tokenizer = Tokenizer.from_file(str(model_dir / "tokenizer.json"))
        self.tokenizer.enable_truncation(self.max_len)
        self.tokenizer.no_padding()            # the file pads to a fixed 128; batches are padded below instead
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        self.session = ort.InferenceSession(str(onnx_file), opts, providers=["CPUExecutionProvider"])
        self._inputs = {i.name for i in self.session.get_inputs()}

    def _batch(self, pieces: Sequence[list[int]]) -> np.ndarray:
        """Embed tokenised texts: padded (id 0, masked out) to the longest, pooled over their own pieces."""
        ids = np.zeros((len(pieces), max(map(len, pieces))), dtype=np.int64)
        mask = np.zeros_like(ids)
        for row, p in enumerate(pieces):
            ids[row, :len(p)] = p
            mask[row, :len(p)] = 1
        feed = {"input_ids": ids, "attention_mask": mask, "token_type_ids": np.zeros_like(ids)}
        tokens = self.session.run(None, {k: v for k, v in feed.items() if k in self._inputs})[0]
        m = mask[..., None].astype(np.float32)
        vecs = (tokens * m).sum(axis=1) / np.clip(m.sum(axis=1), 1e-9, None)
        if self.normalise:
            vecs = vecs / np.clip(np.linalg.norm(vecs, axis=1, keepdims=True), 1e-12, None)
        return vecs.astype(np.float32)

    def encode(self, texts: Sequence[str]) -> np.ndarray:
        texts = list(texts)
        if not texts:
            return np.zeros((0, 384), dtype=np.float32)
        (rows, vecs), = self.encode_groups(texts, len(texts))         # one group: every text
        out = np.empty_like(vecs)
        out[rows] = vecs
        return out

    def encode_groups(self, texts: Sequence[str], group: int) -> Iterator[tuple[list[int], np.ndarray]]:
        """Embed ``texts``, handing back ``(indices, vectors)`` about ``group`` texts at a time as they are done.

        Every text comes back once, in the order of its batch (by word-piece count), not of ``texts``. The
        batches keep running on :func:`embed_threads` threads while the caller uses a group (a store writes it),
        so the cores stay busy across groups; the last group is the only wait.
        """
        texts = list(texts)
        if not texts:
            return
        pieces = [e.ids for e in self.tokenizer.encode_batch(texts)]
        batches = _by_length(pieces)
        workers = min(embed_threads(), len(batches))
        if workers == 1:
            done: Iterator[np.ndarray] = (self._batch([pieces[i] for i in rows]) for rows in batches)
            yield from _grouped(batches, done, group)
            return
        pool = ThreadPoolExecutor(workers)
        try:
            futures = [pool.submit(self._batch, [pieces[i] for i in rows]) for rows in batches]
            yield from _grouped(batches, (f.result() for f in futures), group)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _grouped(batches: list[list[int]], vectors: Iterator[np.ndarray],
             group: int) -> Iterator[tuple[list[int], np.ndarray]]:
    """Consecutive batches' rows and vectors joined into groups of at least ``group`` texts (the last may be
    fewer)."""
    rows: list[int] = []
    parts: list[np.ndarray] = []
    for batch, vecs in zip(batches, vectors):
        rows += batch
        parts.append(vecs)
        if len(rows) >= group:
            yield rows, np.concatenate(parts)
            rows, parts = [], []
    if rows:
        yield rows, np.concatenate(parts)


def _by_length(pieces: Sequence[Sequence[int]], budget: int = BATCH_TOKENS) -> list[list[int]]:
    """Indices of ``pieces`` in batches of similar lengths, each at most ``budget`` pieces once padded (a
    longer text alone)."""
    batches: list[list[int]] = []
    for i in sorted(range(len(pieces)), key=lambda i: len(pieces[i])):
        if batches and (len(batches[-1]) + 1) * len(pieces[i]) <= budget:
            batches[-1].append(i)
        else:
            batches.append([i])
    return batches


# -------------------------------------------------------------------------------------------------- export


def export_onnx(reference: ReferenceEncoder, out: Path, model_dir: str | Path | None = None) -> Path:
    """Export the reference's transformer to ``out``, with onnxruntime's own graph optimisations applied once
    and saved (:func:`optimise`), and keep it only if it embeds :data:`PROBES` like the reference
    (cosine ≥ :data:`MIN_COSINE`).

    Raises:
        RuntimeError: the export disagrees with the reference (nothing is kept).
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    raw, made = (out.with_name(f"{kind}.{os.getpid()}.onnx") for kind in ("raw", "optimised"))
    try:
        export_raw(reference, raw)
        optimise(raw, made)
        _check(OnnxEncoder(made, model_dir), reference)
        os.chmod(made, 0o644)
        os.replace(made, out)
    finally:
        for f in (raw, made):
            with contextlib.suppress(OSError):
                f.unlink()
    return out


def export_raw(reference: ReferenceEncoder, out: Path) -> Path:
    """Trace the reference's transformer to ``out`` as plain ONNX operators (eager attention: matrix products
    and a softmax, which onnxruntime then fuses), unoptimised and unchecked: :func:`export_onnx`'s first step,
    and what ``bench/bench_index_limits.py`` quantises."""
    import torch

    transformer = reference.model[0].auto_model
    attention = transformer.config._attn_implementation
    transformer.set_attn_implementation("eager")

    class _Hidden(torch.nn.Module):
        def __init__(self, m: Any):
            super().__init__()
            self.m = m

        def forward(self, input_ids: Any, attention_mask: Any, token_type_ids: Any) -> Any:
            return self.m(input_ids=input_ids, attention_mask=attention_mask,
                          token_type_ids=token_type_ids).last_hidden_state

    names = ["input_ids", "attention_mask", "token_type_ids"]
    dummy = tuple(torch.ones(2, 8, dtype=torch.long) for _ in names)
    try:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")            # the tracer's notes on shapes it treats as constants
            torch.onnx.export(_Hidden(transformer).eval(), dummy, str(out), input_names=names,
                              output_names=["last_hidden_state"], opset_version=17, dynamo=False,
                              dynamic_axes={n: {0: "batch", 1: "tokens"} for n in [*names, "last_hidden_state"]})
    finally:
        transformer.set_attn_implementation(attention)
    return out


def optimise(raw: Path, out: Path) -> None:
    """Write ``raw`` as onnxruntime optimises it (constant folding, layer norms, bias + GELU and the scaled
    attention product fused), so no session has to redo it.

    onnxruntime's own fusions, not its ``transformers`` optimiser's: that one's fused ``Attention`` and
    ``SkipLayerNormalization`` kernels cost ~7 % more per text on this CPU (2 EPYC cores, alternated) than the
    plain matrix products they replace, whose kernels are faster. The *extended* level is portable: what the
    *all* level adds is layout for the CPU it runs on, which a session still applies when it loads the file.
    """
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
    opts.optimized_model_filepath = str(out)
    ort.InferenceSession(str(raw), opts, providers=["CPUExecutionProvider"])


def _check(onnx: OnnxEncoder, reference: ReferenceEncoder) -> None:
    a, b = onnx.encode(PROBES), reference.encode(PROBES)
    worst = float((a * b).sum(axis=1).min())
    if worst < MIN_COSINE:
        raise RuntimeError(f"ONNX export disagrees with sentence-transformers (cosine {worst:.6f} < {MIN_COSINE})")


# ----------------------------------------------------------------------------------------- the one encoder


_ENCODER: Encoder | None = None
_REFERENCE: ReferenceEncoder | None = None
_LOCK = threading.RLock()


def reference() -> ReferenceEncoder:
    """The sentence-transformers encoder, loaded once per process."""
    global _REFERENCE
    with _LOCK:
        if _REFERENCE is None:
            _REFERENCE = ReferenceEncoder()
        return _REFERENCE


def encoder() -> Encoder:
    """The process's encoder: the ONNX export when there is one (made now if missing), else the reference."""
    global _ENCODER
    with _LOCK:
        if _ENCODER is None:
            _ENCODER = _choose()
        return _ENCODER


def _choose() -> Encoder:
    if os.environ.get("ARRC_EMBEDDING", "").lower() == "reference":
        return reference()
    path = export_path()
    if not path.is_file():
        try:
            export_onnx(reference(), path)
        except Exception as exc:      # no onnx package, a disagreeing export: the reference still embeds
            print(f"note: embedding with sentence-transformers (no ONNX export: {exc})", file=sys.stderr)
            return reference()
    return OnnxEncoder(path)


@contextlib.contextmanager
def using(enc: Encoder) -> Iterator[Encoder]:
    """Embed with ``enc`` inside the block (tests and benches compare encoders)."""
    global _ENCODER
    with _LOCK:
        before, _ENCODER = _ENCODER, enc
    try:
        yield enc
    finally:
        with _LOCK:
            _ENCODER = before


def embed(texts: Sequence[str]) -> np.ndarray:
    """Unit-norm 384-d float32 embeddings (so cosine similarity = dot product), one row per text."""
    if not texts:
        return np.zeros((0, 384), dtype=np.float32)
    return encoder().encode(texts)


def embed_groups(texts: Sequence[str], group: int) -> Iterator[tuple[list[int], np.ndarray]]:
    """:func:`embed` handed back ``(indices, vectors)`` about ``group`` texts at a time, as they are done (in any
    order, each text once), so a caller can store one group while the model embeds the next."""
    if not texts:
        return
    enc = encoder()
    if isinstance(enc, OnnxEncoder):
        yield from enc.encode_groups(texts, group)
        return
    for start in range(0, len(texts), group):
        rows = list(range(start, min(start + group, len(texts))))
        yield rows, enc.encode([texts[i] for i in rows])

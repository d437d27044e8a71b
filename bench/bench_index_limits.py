"""Why indexing stops near 2.6x its anchor on this machine: the model's arithmetic against the CPU's.

Run: ``.venv/bin/python bench/bench_index_limits.py [--entries 200] [--day-commit e6d974a]``

Issue 15 asks indexing for 3x the throughput of the day it was filed, with the ONNX query path held to
sentence-transformers (cosine >= 0.99999). ``bench/bench_kb.py`` measures the throughput; this bench measures
what bounds it, on the same synthetic entries (~95 word pieces each):

1. **The anchor is the indexer of the day.** The code at ``--day-commit`` (extracted with ``git archive`` into a
   temporary folder, run in its own process, model and store warm) indexes the entries beside today's code with
   its reference encoder (``bench_kb``'s anchor) and with the ONNX encoder. Skipped without git history.
2. **The model runs near the core's peak.** MiniLM's floating-point work per text (from its ``config.json``: the
   linear layers and the attention products) over its CPU time on one onnxruntime thread, against one large
   matrix product's rate on that thread (the practical peak of the core).
3. **Lower precision is the only big lever left, and it breaks the equality.** The same export quantised to
   int8 (dynamic, per channel): CPU per text, worst cosine to sentence-transformers on the whole knowledge
   base, and recall@k on the labelled set with both index and queries in int8.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("ANONYMIZED_TELEMETRY", "False")

import numpy as np

from arrc_bt.config import load_config
from arrc_bt.knowledge import Retriever, embedding, kb_index, load_entries, query_vector
from arrc_bt.knowledge.paths import model_path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_kb import index_rate, recall, write_synthetic

ROOT = Path(__file__).resolve().parent.parent

#: What the process at ``--day-commit`` runs: the code of the day indexing a folder, model and store warm.
DAY_DRIVER = """
import json, os, sys, time
from pathlib import Path
sys.path.insert(0, os.getcwd())
from arrc_bt.config import load_config
from arrc_bt.knowledge import embed, kb_index
cfg, syn, warm, run = load_config(), Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
embed(["warm up"])
kb_index(cfg, store=warm / "store", knowledge=warm / "kb")
t, c = time.perf_counter(), time.process_time()
rep = kb_index(cfg, store=syn.parent / f"day_store{run}", knowledge=syn)
print(json.dumps({"n": rep.total, "wall": time.perf_counter() - t, "cpu": time.process_time() - c}))
"""


def day_rate(commit: str, syn: Path, tmp: Path, run: int = 0) -> tuple[float, float] | None:
    """The indexer at ``commit`` on ``syn`` (entries per wall and per CPU second; ``run`` numbers its store), or
    None without git history."""
    tree = tmp / f"day-{commit}"
    if tree.is_dir():
        return _day_index(tree, syn, tmp, run)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "arrc_bt", "config", "knowledge",
                              "pyproject.toml"], capture_output=True)
    if archive.returncode != 0:
        return None
    tree.mkdir()
    (tmp / "day.tar").write_bytes(archive.stdout)
    with tarfile.open(tmp / "day.tar") as tar:
        tar.extractall(tree, filter="data")
    write_synthetic(tmp / "day_warm" / "kb", 3, seed=9)
    return _day_index(tree, syn, tmp, run)


def _day_index(tree: Path, syn: Path, tmp: Path, run: int) -> tuple[float, float]:
    warm = tmp / "day_warm"
    shutil.rmtree(warm / "store", ignore_errors=True)
    out = subprocess.run([sys.executable, "-c", DAY_DRIVER, str(syn), str(warm), str(run)], cwd=tree,
                         capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(tree)})
    if out.returncode != 0:
        raise RuntimeError(f"the indexer at {tree.name} failed:\n{out.stderr[-2000:]}")
    r = json.loads(out.stdout.strip().splitlines()[-1])
    return r["n"] / r["wall"], r["n"] / r["cpu"]


def model_gflop(pieces: int) -> float:
    """MiniLM's multiply-adds for one text of ``pieces`` word pieces, in GFLOP (2 per multiply-add): per layer the
    four attention projections, the two feed-forward products and the two attention products."""
    c = json.loads((Path(model_path()) / "config.json").read_text())
    h, i, layers = c["hidden_size"], c["intermediate_size"], c["num_hidden_layers"]
    per_layer = pieces * (4 * h * h + 2 * h * i) + 2 * pieces * pieces * h
    return 2 * layers * per_layer / 1e9


def peak_gflops(rows: int, inner: int, cols: int, repeat: int = 20) -> float:
    """One onnxruntime thread's rate on one ``rows x inner @ inner x cols`` product (a one-node graph)."""
    import onnx
    import onnxruntime as ort
    from onnx import TensorProto, helper, numpy_helper

    w = np.random.default_rng(0).standard_normal((inner, cols)).astype(np.float32)
    graph = helper.make_graph([helper.make_node("MatMul", ["x", "w"], ["y"])], "mm",
                              [helper.make_tensor_value_info("x", TensorProto.FLOAT, [rows, inner])],
                              [helper.make_tensor_value_info("y", TensorProto.FLOAT, [rows, cols])],
                              [numpy_helper.from_array(w, "w")])
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(onnx.helper.make_model(graph).SerializeToString(), opts,
                                providers=["CPUExecutionProvider"])
    x = np.random.default_rng(1).standard_normal((rows, inner)).astype(np.float32)
    sess.run(None, {"x": x})
    c = time.process_time()
    for _ in range(repeat):
        sess.run(None, {"x": x})
    return 2 * rows * inner * cols * repeat / (time.process_time() - c) / 1e9


def cpu_ms_per_text(enc: embedding.OnnxEncoder, docs: list[str], rounds: int = 3) -> float:
    """CPU milliseconds a text on one inference thread (``ARRC_EMBED_THREADS=1`` is set by :func:`main`): the
    best of ``rounds`` passes over ``docs`` after one unmeasured pass (the session's buffers grow on first use)."""
    enc.encode(docs)
    best = math.inf
    for _ in range(rounds):
        c = time.process_time()
        enc.encode(docs)
        best = min(best, time.process_time() - c)
    return best / len(docs) * 1e3


def int8_export(tmp: Path) -> Path:
    """The reference's export quantised to int8 (dynamic, per channel) and optimised like the shipped one."""
    from onnxruntime.quantization import QuantType, quantize_dynamic

    raw, quant, out = tmp / "raw.onnx", tmp / "int8.onnx", tmp / "int8_opt.onnx"
    embedding.export_raw(embedding.reference(), raw)
    quantize_dynamic(str(raw), str(quant), weight_type=QuantType.QInt8, per_channel=True, reduce_range=True)
    embedding.optimise(quant, out)
    return out


def precision(cfg, tmp: Path, syn_docs: list[str], fig: dict) -> list[tuple[str, str]]:
    """fp32 (the shipped export) against int8: CPU a text, agreement with sentence-transformers, recall@k."""
    docs = [e.document() for e in load_entries(cfg)]
    ref = embedding.reference().encode(docs)
    encs = {"fp32": embedding.encoder(), "int8": embedding.OnnxEncoder(int8_export(tmp))}
    rows = []
    for name, enc in encs.items():
        ms = cpu_ms_per_text(enc, syn_docs)
        worst = float(np.min(np.sum(enc.encode(docs) * ref, axis=1)))
        with embedding.using(enc):
            query_vector.cache_clear()
            kb_index(cfg, store=tmp / f"store_{name}")
            rec = recall(Retriever(cfg, store=tmp / f"store_{name}", auto_index=False), (1, 3, 5))
        query_vector.cache_clear()
        fig[name] = {"cpu_ms_per_text": ms, "worst_cosine": worst, "recall": rec}
        rows.append((f"{name}: CPU a text (1 thread), worst cosine to sentence-transformers ({len(docs)} entries), "
                     "recall@1/3/5", f"{ms:.1f} ms, {worst:.6f}, " + " / ".join(f"{v:.3f}" for v in rec.values())))
    gain = fig["fp32"]["cpu_ms_per_text"] / fig["int8"]["cpu_ms_per_text"]
    rows.append(("  int8's gain per CPU second (the equality needs >= 0.99999)", f"{gain:.2f}x"))
    return rows


def ceiling(syn_docs: list[str], fig: dict) -> list[tuple[str, str]]:
    """The shipped model's rate on one thread against one large product's, and what both cores could give."""
    enc = embedding.encoder()
    pieces = float(np.mean([len(e.ids) for e in enc.tokenizer.encode_batch(syn_docs)]))
    ms = cpu_ms_per_text(enc, syn_docs)
    model = model_gflop(round(pieces)) / (ms / 1e3)
    peak = peak_gflops(384, 384, 1536)
    big = peak_gflops(2048, 2048, 2048, repeat=3)
    fig.update(pieces=pieces, model_ms=ms, model_gflops=model, peak_gflops=peak, big_gflops=big)
    return [(f"model on one thread ({pieces:.0f} pieces a text, {model_gflop(round(pieces)):.2f} GFLOP)",
             f"{ms:.1f} CPU-ms a text = {model:.0f} GFLOP/s"),
            ("one MatMul on one thread, 384x384 @ 384x1536 (a feed-forward product) / 2048^3",
             f"{peak:.0f} / {big:.0f} GFLOP/s (the model at {model / max(peak, big):.0%} of the faster)")]


def bound(fig: dict, ref: tuple[float, float], onnx: tuple[float, float]) -> list[tuple[str, str]]:
    """The most the index could give against its anchor: every core busy all the time, the model at the one
    product's rate, and the rest of an entry (parse, tokenise, pool, store) as today's index spends it."""
    model_ideal = model_gflop(round(fig["pieces"])) / max(fig["peak_gflops"], fig["big_gflops"]) * 1e3
    rest = max(0.0, 1e3 / onnx[1] - fig["model_ms"])
    cores = embedding.embed_threads()
    best = cores * 1e3 / (model_ideal + rest)
    fig.update(bound_rate=best, bound_ratio=best / ref[1])
    return [(f"bound: {cores} cores at the product's rate ({model_ideal:.1f} ms a text) + {rest:.1f} ms the rest",
             f"{best:.1f} entries/s = {best / ref[1]:.2f}x the anchor's rate per CPU-s (its one thread; target 3x)")]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--entries", type=int, default=200, help="synthetic entries to index and embed")
    ap.add_argument("--day-commit", default="e6d974a", help="the commit whose indexer is the anchor of the day")
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    args = ap.parse_args()
    os.environ["ARRC_EMBED_THREADS"] = "1"          # per-text costs on one thread; the index rows set their own
    cfg, fig, rows = load_config(), {}, []
    if embedding.encoder().kind != "onnx":          # made now if this machine has no export yet
        print("bench_index_limits: no ONNX export could be made (see `arrc kb index`'s note)", file=sys.stderr)
        return 2
    tmp = Path(tempfile.mkdtemp(prefix="bench_limits_"))
    try:
        syn = tmp / "synthetic"
        write_synthetic(syn, args.entries)
        syn_docs = [e.document() for e in load_entries(cfg, syn)]
        rows += ceiling(syn_docs, fig)
        rows += precision(cfg, tmp, syn_docs, fig)
        del os.environ["ARRC_EMBED_THREADS"]
        index_rate(cfg, syn, tmp / "warm_store", embedding.encoder())          # chromadb and both models warm
        runs: dict[str, list[tuple[float, float]]] = {"day": [], "reference": [], "onnx": []}
        for i in range(2):                                                # alternated: the host's speed drifts
            day = day_rate(args.day_commit, syn, tmp, i)
            if day is not None:
                runs["day"].append(day)
            runs["reference"].append(index_rate(cfg, syn, tmp / f"ref_store{i}", embedding.reference()))
            runs["onnx"].append(index_rate(cfg, syn, tmp / f"onnx_store{i}", embedding.encoder()))
        best = {k: (max(w for w, _ in v), max(c for _, c in v)) if v else None for k, v in runs.items()}
        day, ref, onnx = best["day"], best["reference"], best["onnx"]
        fig.update(day=day, reference=ref, onnx=onnx)
        if day is not None:
            rows.append((f"indexer of {args.day_commit} (sentence-transformers, 1 thread), entries/s wall, per CPU-s",
                         f"{day[0]:.1f}, {day[1]:.1f}"))
        rows.append(("today's indexer with sentence-transformers (bench_kb's anchor)", f"{ref[0]:.1f}, {ref[1]:.1f}"))
        rows.append((f"today's indexer with ONNX ({embedding.embed_threads()} threads)",
                     f"{onnx[0]:.1f}, {onnx[1]:.1f}  ({onnx[0] / ref[0]:.2f}x the anchor"
                     + (f", {onnx[0] / day[0]:.2f}x the indexer of the day)" if day else ")")))
        rows += bound(fig, ref, onnx)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"\nbench_index_limits  (cores: {os.cpu_count()}, load avg: {os.getloadavg()[0]:.1f}, "
          f"{args.entries} synthetic entries)")
    width = max(len(a) for a, _ in rows)
    for a, b in rows:
        print(f"{a:<{width}}  {b}")
    if args.json:
        Path(args.json).write_text(json.dumps(fig, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

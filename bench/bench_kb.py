"""Benchmark of the knowledge base: recall, index build, query latency, instruction -> validated plan.

Run: ``.venv/bin/python bench/bench_kb.py [--synthetic 10000] [--queries 200] [--no-server] [--json FILE]``,
or ``--split N`` for only where indexing N synthetic entries spends its CPU (parse, tokenise, model, Chroma).

Prints one table. Figures:

- recall@k on ``tests/data/retrieval_labels.yaml`` (fraction of the needed entries in the top k), for the
  hybrid ranking used by the planners and for the plain cosine ranking;
- index build time of the shipped KB into a fresh embedded store, and a re-index with nothing changed;
- indexing throughput (entries per second: parse + embed + store) of N synthetic entries (default 200) with
  the ONNX encoder against the anchor, sentence-transformers as it indexed before (one torch thread, batches
  of 64), each into a fresh store, alternated twice so load on the machine lands on both; the ONNX path also
  re-indexed with nothing changed;
- the embedding itself: the two encoders on the shipped knowledge base (worst cosine, throughput);
- query latency p50/p95 (embed + search + re-rank) against the embedded store and a ``chroma run`` server;
- instruction -> validated plan latency with the offline planner (retrieval included).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("ANONYMIZED_TELEMETRY", "False")

import yaml

from arrc_bt.config import load_config
from arrc_bt.knowledge import (
    DEFAULT_KB_DIR,
    Retriever,
    embedding,
    embedding_model,
    kb_index,
    load_entries,
    query_vector,
    store,
)
from arrc_bt.planners import plan_instruction

ROOT = Path(__file__).resolve().parent.parent
LABELS = yaml.safe_load((ROOT / "tests" / "data" / "retrieval_labels.yaml").read_text())


def pct(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, max(0, round(q * (len(v) - 1))))]


def recall(r: Retriever, ks: tuple[int, ...]) -> dict[int, float]:
    tot = dict.fromkeys(ks, 0.0)
    for item in LABELS:
        scene = [{"label": lb, "stale": False} for lb in item.get("scene", [])]
        ids = [h.id for h in r.retrieve(item["q"], scene, k=max(ks))]
        for k in ks:
            tot[k] += sum(x in ids[:k] for x in item["need"]) / len(item["need"])
    return {k: v / len(LABELS) for k, v in tot.items()}


def query_latency(r: Retriever, n: int) -> tuple[float, float]:
    qs = [item["q"] for item in LABELS]
    r.retrieve(qs[0], k=5)
    times = []
    for i in range(n):
        query_vector.cache_clear()          # every timed query embeds afresh, like a new instruction
        t = time.perf_counter()
        r.retrieve(qs[i % len(qs)], [{"label": "bottle", "stale": False}], k=5)
        times.append(time.perf_counter() - t)
    return pct(times, 0.5) * 1e3, pct(times, 0.95) * 1e3


OBJECTS = ["bottle", "box", "screwdriver", "tray", "cube", "can", "block", "cup", "tape", "sponge", "marker"]
VERBS = ["grasp", "approach", "lift", "carry", "place", "release", "scan for", "hover above", "inspect", "avoid"]
_WORD_TEXT = ("slowly carefully firmly gently above below across along the handle rim lid neck body edge wall "
         "surface table tray gripper fingers pads force speed height clearance tag camera depth view "
         "scan approach retreat descend motion path collision safety limit margin object target")
WORDS = _WORD_TEXT.split()


def write_synthetic(folder: Path, n: int, seed: int = 0) -> None:
    rng = random.Random(seed)
    folder.mkdir(parents=True)
    for i in range(n):
        obj, verb = rng.choice(OBJECTS), rng.choice(VERBS)
        speed = rng.choice([20, 30, 40, 60, 80])
        body = f"To {verb} the {obj}, " + " ".join(rng.choice(WORDS) for _ in range(70)) + "."
        (folder / f"syn-{i:05d}.md").write_text(
            f"---\nid: syn-{i:05d}\nkind: {rng.choice(['primitive', 'safety', 'affordance'])}\n"
            f"objects: [{obj}]\ntags: [{verb.split()[0]}, synthetic]\n"
            f"params:\n  DESCEND_TO_GRASP: {{speed_mm_s: {speed}}}\n---\n{body}\n")


#: Entries the anchor indexes at most (its rate on them stands in for a larger set).
ANCHOR_MAX = 400


def index_rate(cfg, syn: Path, store: Path, enc) -> tuple[float, float]:
    """Entries per wall second and per CPU second (all threads) of a full index of ``syn`` into a new ``store``
    folder with encoder ``enc``."""
    if store.exists():
        raise ValueError(f"{store} exists: a store folder reused in one process keeps its client's entries")
    with embedding.using(enc):
        t, cpu = time.perf_counter(), time.process_time()
        rep = kb_index(cfg, store=store, knowledge=syn)
        return rep.total / (time.perf_counter() - t), rep.total / (time.process_time() - cpu)


def throughput(cfg, tmp: Path, n: int, fig: dict) -> list[tuple[str, str]]:
    """Indexing throughput, ONNX against the reference, alternated; the best of two rounds of each."""
    syn = tmp / "synthetic"
    write_synthetic(syn, n)
    anchor_syn = syn
    if n > ANCHOR_MAX:                  # the anchor's rate on the first entries stands in (10,000 take it 13 min)
        anchor_syn = tmp / "synthetic_anchor"
        write_synthetic(anchor_syn, ANCHOR_MAX)
    onnx, ref = embedding.encoder(), embedding.reference()
    rates: dict[str, list[tuple[float, float]]] = {"onnx": [], "reference": []}
    for i in range(2 if n <= ANCHOR_MAX else 1):
        rates["onnx"].append(index_rate(cfg, syn, tmp / f"syn_onnx{i}", onnx))
        rates["reference"].append(index_rate(cfg, anchor_syn, tmp / f"syn_ref{i}", ref))
    best = {k: max(w for w, _ in v) for k, v in rates.items()}
    per_cpu = {k: max(c for _, c in v) for k, v in rates.items()}
    fig.update(index_rate_onnx=best["onnx"], index_rate_reference=best["reference"], index_n=n,
               index_speedup=best["onnx"] / best["reference"], index_10k_minutes=10000 / best["onnx"] / 60,
               embed_threads=embedding.embed_threads(), index_cpu_rate_onnx=per_cpu["onnx"],
               index_cpu_rate_reference=per_cpu["reference"])
    with embedding.using(onnx):
        rep = kb_index(cfg, store=tmp / "syn_onnx0", knowledge=syn)
    fig["reindex_unchanged_s"] = rep.seconds
    return [(f"index {n} synthetic entries, ONNX ({embedding.embed_threads()} threads)",
             f"{best['onnx']:.1f} entries/s  (10,000 in {fig['index_10k_minutes']:.1f} min)"),
            (f"index {min(n, ANCHOR_MAX)} synthetic entries, anchor: sentence-transformers, 1 thread",
             f"{best['reference']:.1f} entries/s  ({fig['index_speedup']:.2f}x faster with ONNX; target >= 3x)"),
            ("  the same per CPU second (all threads), ONNX / anchor",
             f"{per_cpu['onnx']:.1f} / {per_cpu['reference']:.1f} entries per CPU-s"),
            (f"re-index {n} synthetic, nothing changed ({len(rep.embedded)} embedded)", f"{rep.seconds:.2f} s")]


def split(cfg, tmp: Path, n: int, fig: dict) -> list[tuple[str, str]]:
    """Where a full index of ``n`` synthetic entries spends its CPU, per entry: parsing the files, tokenising,
    the model (on one thread, and on all), Chroma's upsert; then the whole index (the parts overlap there)."""
    import numpy as np

    syn = tmp / "synthetic_split"
    write_synthetic(syn, n)
    enc = embedding.encoder()
    enc.encode(["warm up"] * 4)
    ms: dict[str, float] = {}

    def cpu(name: str, fn):
        c = time.process_time()
        out = fn()
        ms[name] = (time.process_time() - c) / n * 1e3
        return out

    entries = cpu("parse", lambda: load_entries(cfg, syn))
    docs = [e.document() for e in entries]
    if hasattr(enc, "tokenizer"):
        cpu("tokenise", lambda: enc.tokenizer.encode_batch(docs))
    threads = os.environ.get("ARRC_EMBED_THREADS")
    os.environ["ARRC_EMBED_THREADS"] = "1"
    cpu("model, 1 thread", lambda: enc.encode(docs))
    if threads is None:
        del os.environ["ARRC_EMBED_THREADS"]
    else:
        os.environ["ARRC_EMBED_THREADS"] = threads
    vecs = cpu(f"model, {embedding.embed_threads()} threads", lambda: enc.encode(docs))
    col = store.open_collection(syn, tmp / "split_store")
    metas = [{**store.entry_metadata(e), "emb_print": store._vector_print(v)} for e, v in zip(entries, vecs)]
    cpu("chroma upsert", lambda: col.upsert(ids=[e.id for e in entries], documents=docs,
                                            embeddings=np.asarray(vecs).tolist(), metadatas=metas))
    with embedding.using(enc):
        t = time.perf_counter()
        cpu("whole index", lambda: kb_index(cfg, store=tmp / "split_index", knowledge=syn))
        wall = time.perf_counter() - t
    fig["index_split_cpu_ms"] = ms
    return [(f"index split, CPU-ms per entry ({n} synthetic, ~95 word pieces each)",
             "  ".join(f"{k} {v:.2f}" for k, v in ms.items())),
            ("  the whole index's wall time per entry", f"{wall / n * 1e3:.2f} ms ({n / wall:.1f} entries/s)")]


def encoders(cfg, fig: dict) -> list[tuple[str, str]]:
    """The two encoders on the shipped knowledge base: agreement and speed."""
    import numpy as np

    docs = [e.document() for e in load_entries(cfg)]
    out = {}
    for enc in (embedding.encoder(), embedding.reference()):
        enc.encode(docs[:4])
        t = time.perf_counter()
        out[enc.kind] = (enc.encode(docs), time.perf_counter() - t)
    worst = float(np.min(np.sum(out["onnx"][0] * out["reference"][0], axis=1)))
    fig["kb_worst_cosine"] = worst
    return [(f"ONNX vs sentence-transformers on the {len(docs)} shipped entries", f"worst cosine {worst:.7f}"),
            ("  embedding time, ONNX / sentence-transformers",
             f"{out['onnx'][1]:.2f} s / {out['reference'][1]:.2f} s")]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(path: Path) -> tuple[subprocess.Popen, str]:
    port = free_port()
    proc = subprocess.Popen([str(Path(sys.executable).parent / "chroma"), "run", "--host", "127.0.0.1", "--port",
                             str(port), "--path", str(path)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while True:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return proc, f"http://127.0.0.1:{port}"
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("chroma server did not start") from None
            time.sleep(0.2)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--synthetic", type=int, default=200, help="synthetic entries to index (0 = skip)")
    ap.add_argument("--queries", type=int, default=200, help="queries per latency figure")
    ap.add_argument("--no-server", action="store_true", help="skip the Chroma server figures")
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON (bench/report.py reads it)")
    ap.add_argument("--split", type=int, metavar="N", default=0,
                    help="only the CPU split of indexing N synthetic entries (parse, tokenise, model, Chroma)")
    args = ap.parse_args()
    if args.split:
        tmp = Path(tempfile.mkdtemp(prefix="bench_kb_"))
        try:
            rows = split(load_config(), tmp, args.split, {})
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        print(f"\nbench_kb --split  (cores: {os.cpu_count()}, load avg: {os.getloadavg()[0]:.1f})")
        for a, b in rows:
            print(f"{a}  {b}")
        return 0
    cfg = load_config()
    rows: list[tuple[str, str]] = []
    fig: dict = {}
    tmp = Path(tempfile.mkdtemp(prefix="bench_kb_"))
    try:
        t = time.perf_counter()
        embedding_model()
        rows.append((f"model load (once per process, {embedding_model().kind})", f"{time.perf_counter() - t:.2f} s"))
        rows += encoders(cfg, fig)
        kb = tmp / "knowledge"
        shutil.copytree(DEFAULT_KB_DIR, kb)
        store = tmp / "store"
        rep = kb_index(cfg, store=store, knowledge=kb)
        rows.append((f"index shipped KB ({rep.total} entries, fresh store)", f"{rep.seconds:.2f} s"))
        rep = kb_index(cfg, store=store, knowledge=kb)
        rows.append(("re-index, nothing changed (after start-up)", f"{rep.seconds * 1e3:.0f} ms"))
        (kb / "template-scan.md").write_text((kb / "template-scan.md").read_text() + "\nEdited.\n")
        rep = kb_index(cfg, store=store, knowledge=kb)
        rows.append((f"re-index, one entry edited ({len(rep.embedded)} embedded)", f"{rep.seconds * 1e3:.0f} ms"))
        shutil.copy(DEFAULT_KB_DIR / "template-scan.md", kb / "template-scan.md")
        kb_index(cfg, store=store, knowledge=kb)

        r = Retriever(cfg, knowledge=kb, store=store)
        ks = (1, 3, 5, 8)
        rec = recall(r, ks)
        r_dense = Retriever(cfg, knowledge=kb, store=store, hybrid=False)
        rec_dense = recall(r_dense, ks)
        rows.append((f"recall@k hybrid ({len(LABELS)} labelled instructions)",
                     "  ".join(f"@{k} {rec[k]:.3f}" for k in ks)))
        rows.append(("recall@k dense cosine only", "  ".join(f"@{k} {rec_dense[k]:.3f}" for k in ks)))
        with embedding.using(embedding.reference()):
            query_vector.cache_clear()
            rec_ref = recall(r, ks)
        query_vector.cache_clear()
        rows.append(("recall@k hybrid, queries embedded by sentence-transformers",
                     "  ".join(f"@{k} {rec_ref[k]:.3f}" for k in ks)))
        fig.update(recall5=rec[5], recall5_reference=rec_ref[5], recall5_dense=rec_dense[5])

        p50, p95 = query_latency(r, args.queries)
        rows.append(("query latency, embedded store (k=5)", f"p50 {p50:.1f} ms  p95 {p95:.1f} ms"))
        fig.update(query_p50_ms=p50, query_p95_ms=p95)

        times = []
        instructions = [item["q"] for item in LABELS]
        ok = 0
        for i in range(max(len(instructions), 100)):
            query_vector.cache_clear()
            t = time.perf_counter()
            try:
                plan_instruction(instructions[i % len(instructions)], cfg, "offline", retriever=r)
                ok += 1
            except Exception:      # unplannable labelled queries (e.g. "how fast may the arm move") count too
                pass
            times.append(time.perf_counter() - t)
        rows.append((f"instruction -> validated plan, offline ({ok}/{len(times)} planned)",
                     f"p50 {pct(times, 0.5) * 1e3:.1f} ms  p95 {pct(times, 0.95) * 1e3:.1f} ms"))

        if not args.no_server:
            proc, url = start_server(tmp / "server")
            try:
                rep = kb_index(cfg, chroma_url=url, knowledge=kb)
                rows.append((f"index shipped KB into chroma server ({url})", f"{rep.seconds:.2f} s"))
                rs = Retriever(cfg, knowledge=kb, chroma_url=url)
                p50, p95 = query_latency(rs, args.queries)
                rows.append(("query latency, chroma server (k=5)", f"p50 {p50:.1f} ms  p95 {p95:.1f} ms"))
            finally:
                proc.send_signal(signal.SIGTERM)
                proc.wait(timeout=30)

        if args.synthetic:
            rows += throughput(cfg, tmp, args.synthetic, fig)
            rsyn = Retriever(cfg, knowledge=tmp / "synthetic", store=tmp / "syn_onnx0", auto_index=False)
            p50, p95 = query_latency(rsyn, args.queries)
            rows.append((f"query latency, {args.synthetic} entries embedded (k=5)",
                         f"p50 {p50:.1f} ms  p95 {p95:.1f} ms"))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    width = max(len(a) for a, _ in rows)
    print(f"\nbench_kb  (cores: {os.cpu_count()}, load avg: {os.getloadavg()[0]:.1f})")
    print("-" * (width + 40))
    for a, b in rows:
        print(f"{a:<{width}}  {b}")
    if args.json:
        Path(args.json).write_text(json.dumps(fig, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

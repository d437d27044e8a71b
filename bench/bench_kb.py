"""Benchmark of the knowledge base: recall, index build, query latency, instruction -> validated plan.

Run: ``.venv/bin/python bench/bench_kb.py [--synthetic 10000] [--queries 200] [--no-server]``

Prints one table. Figures:

- recall@k on ``tests/data/retrieval_labels.yaml`` (fraction of the needed entries in the top k), for the
  hybrid ranking used by the planners and for the plain cosine ranking;
- index build time of the shipped KB into a fresh embedded store, and a re-index with nothing changed;
- index build time of N synthetic entries (default 10,000) written as markdown files;
- query latency p50/p95 (embed + search + re-rank) against the embedded store and a ``chroma run`` server;
- instruction -> validated plan latency with the offline planner (retrieval included).
"""

from __future__ import annotations

import argparse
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
from arrc_bt.knowledge import DEFAULT_KB_DIR, Retriever, embedding_model, kb_index, query_vector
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
    ap.add_argument("--synthetic", type=int, default=10000, help="synthetic entries to index (0 = skip)")
    ap.add_argument("--queries", type=int, default=200, help="queries per latency figure")
    ap.add_argument("--no-server", action="store_true", help="skip the Chroma server figures")
    args = ap.parse_args()
    cfg = load_config()
    rows: list[tuple[str, str]] = []
    tmp = Path(tempfile.mkdtemp(prefix="bench_kb_"))
    try:
        t = time.perf_counter()
        embedding_model()
        rows.append(("model load (once per process)", f"{time.perf_counter() - t:.2f} s"))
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

        p50, p95 = query_latency(r, args.queries)
        rows.append(("query latency, embedded store (k=5)", f"p50 {p50:.1f} ms  p95 {p95:.1f} ms"))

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
            syn = tmp / "synthetic"
            write_synthetic(syn, args.synthetic)
            t = time.perf_counter()
            rep = kb_index(cfg, store=tmp / "syn_store", knowledge=syn)
            rows.append((f"index {rep.total} synthetic entries (parse + embed + store)",
                         f"{time.perf_counter() - t:.1f} s"))
            rep = kb_index(cfg, store=tmp / "syn_store", knowledge=syn)
            rows.append((f"re-index {rep.total} synthetic, nothing changed", f"{rep.seconds:.2f} s"))
            rsyn = Retriever(cfg, knowledge=syn, store=tmp / "syn_store", auto_index=False)
            p50, p95 = query_latency(rsyn, args.queries)
            rows.append((f"query latency, {rep.total} entries embedded (k=5)", f"p50 {p50:.1f} ms  p95 {p95:.1f} ms"))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    width = max(len(a) for a, _ in rows)
    print(f"\nbench_kb  (cores: {os.cpu_count()}, load avg: {os.getloadavg()[0]:.1f})")
    print("-" * (width + 40))
    for a, b in rows:
        print(f"{a:<{width}}  {b}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

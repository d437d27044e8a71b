"""Running the trials: one after another, in ``--workers K`` processes, or as Ray tasks (``--ray [ADDRESS]``).

However they run, each trial is the same pure function (:func:`arrc_bt.eval.trials.run_trial`) of its spec, so the
rows are the same; only their order in ``results.jsonl`` (completion order) and their ``wall`` fields differ. Each
row is appended and flushed the moment its trial ends, so a killed eval loses at most the trials that were
running, and :func:`pending` lets the next invocation skip every key already written (resume).

Ray is imported only here, only when ``--ray`` is given. Without an address a local Ray is started (and shut down
afterwards); with one (``ray://head:10001`` or ``auto``) the trials run on that cluster, whose workers must have
this package and its config installed (docs/EVALUATION.md).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

from arrc_bt.eval.trials import TrialSpec, run_trial

RESULTS = "results.jsonl"

#: What a worker process (or Ray worker) sets before its first trial: no model-loading chatter, no telemetry.
QUIET_ENV = {"TRANSFORMERS_VERBOSITY": "error", "HF_HUB_DISABLE_PROGRESS_BARS": "1", "TQDM_DISABLE": "1",
             "ANONYMIZED_TELEMETRY": "False", "HF_HUB_OFFLINE": os.environ.get("HF_HUB_OFFLINE", "1")}


def read_rows(out: Path) -> list[dict[str, Any]]:
    """The rows in ``out/results.jsonl``; a last line cut short by a kill is ignored (its trial runs again)."""
    path = Path(out) / RESULTS
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def pending(specs: Sequence[TrialSpec], out: Path) -> list[TrialSpec]:
    """The specs whose key has no row yet in ``out/results.jsonl``."""
    done = {r.get("key") for r in read_rows(out)}
    return [s for s in specs if s.key not in done]


def rewrite_rows(out: Path, rows: Sequence[dict[str, Any]]) -> None:
    """Replace ``out/results.jsonl`` with ``rows`` (written aside, then renamed: a kill leaves the old file)."""
    path = Path(out) / RESULTS
    tmp = path.with_suffix(".jsonl.tmp")
    tmp.write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in rows), encoding="utf-8")
    tmp.replace(path)


class RowWriter:
    """Appends rows to results.jsonl, one flushed line each (a cut-off last line is what a kill can leave)."""

    def __init__(self, out: Path):
        self.path = Path(out) / RESULTS
        self.path.parent.mkdir(parents=True, exist_ok=True)
        text = self.path.read_text(encoding="utf-8") if self.path.is_file() else ""
        self._fh = self.path.open("a", encoding="utf-8")
        if text and not text.endswith("\n"):
            self._fh.write("\n")              # end the half-written line of a killed run

    def write(self, row: dict[str, Any]) -> None:
        self._fh.write(json.dumps(row, sort_keys=True) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


def _quiet() -> None:
    for k, v in QUIET_ENV.items():
        os.environ.setdefault(k, v)


def _worker_trial(spec: TrialSpec) -> dict[str, Any]:
    _quiet()
    return run_trial(spec)


def serial(specs: Iterable[TrialSpec]) -> Iterator[dict[str, Any]]:
    for spec in specs:
        yield run_trial(spec)


def processes(specs: Sequence[TrialSpec], workers: int) -> Iterator[dict[str, Any]]:
    """``workers`` spawned processes (spawn, not fork: PyBullet and torch state must not be shared)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_quiet) as pool:
        futures = [pool.submit(_worker_trial, s) for s in specs]
        for f in as_completed(futures):
            yield f.result()


def ray_tasks(specs: Sequence[TrialSpec], address: str | None, workers: int | None = None) -> Iterator[dict[str, Any]]:
    """Each trial as a Ray task; a local Ray (``workers`` CPUs, default all) when ``address`` is None."""
    import ray

    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                  "runtime_env": {"env_vars": QUIET_ENV}}
        if address:
            ray.init(address=address, **kwargs)
        else:
            ray.init(num_cpus=workers, **kwargs)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_worker_trial)
        waiting = [remote.remote(s) for s in specs]
        while waiting:
            done, waiting = ray.wait(waiting, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started:
            ray.shutdown()


def index_knowledge(specs: Sequence[TrialSpec]) -> None:
    """Bring the eval's knowledge store up to date once, here, before any worker reads it.

    With ``--chroma-url`` this indexes the shared server every worker (on every machine) retrieves from; otherwise
    the eval's own embedded store ``OUT/kb_store``, which local workers share.
    """
    from arrc_bt.eval.trials import _config
    from arrc_bt.knowledge import kb_index

    retrieving = [s for s in specs if s.condition not in ("rag-off", "scripted")]
    if retrieving:
        s = retrieving[0]
        kb_index(_config(s.config_dir), store=s.store, chroma_url=s.chroma_url, knowledge=s.knowledge)


def run_all(specs: Sequence[TrialSpec], out: Path, workers: int = 1, ray_address: str | bool | None = False,
            progress: Callable[[int], Any] | None = None) -> list[dict[str, Any]]:
    """Run the specs not yet in ``out/results.jsonl``, appending each row as it ends; returns the new rows.

    Args:
        ray_address: False: no Ray; None or "": a local Ray; otherwise the cluster address.
        progress: called with the number of trials to run; returns a bar with ``update(1)`` and ``close()``.
    """
    todo = pending(specs, out)
    if not todo:
        return []
    index_knowledge(todo)
    writer = RowWriter(out)
    bar = progress(len(todo)) if progress is not None else None
    rows = []
    try:
        if ray_address is not False:
            stream = ray_tasks(todo, ray_address or None, workers if workers > 1 else None)
        elif workers > 1:
            stream = processes(todo, workers)
        else:
            stream = serial(todo)
        for row in stream:
            writer.write(row)
            rows.append(row)
            if bar is not None:
                bar.update(1)
    finally:
        writer.close()
        if bar is not None:
            bar.close()
    return rows

"""Run records that cannot be corrupted: one run per folder, whole lines, atomic JSON, a marker until the
summary lands, SIGTERM/SIGHUP handled like Ctrl-C, and ``arrc render`` saying what a record lacks."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from arrc_bt import cli
from arrc_bt.record import MARKER, TRACE_COLUMNS, RecordError, RunRecord
from arrc_bt.signals import SignalStop, stop_on_signals

ROOT = Path(__file__).resolve().parents[1]
PLAN = ROOT / "examples" / "plans" / "screwdriver_to_tray.json"


def _snapshot(tick: int, status: str = "RUNNING") -> str:
    return f"--- tick {tick} t={tick / 60:.2f}s status={status}\n{{-}} Plan [{status}]"


def test_a_record_folder_belongs_to_one_run(tmp_path):
    folder = tmp_path / "r"
    first = RunRecord(folder)
    assert (folder / MARKER).is_file()
    with pytest.raises(RecordError, match="not empty"):
        RunRecord(folder)                              # the second run is refused: no interleaving
    first.finish({"ticks": 0})
    assert not (folder / MARKER).exists() and json.loads((folder / "summary.json").read_text()) == {"ticks": 0}
    with pytest.raises(RecordError, match="not empty"):
        RunRecord(folder)                              # a finished record is not written over either


def test_two_runs_racing_for_an_empty_folder_cannot_both_claim_it(tmp_path, monkeypatch):
    folder = tmp_path / "r"
    RunRecord(folder)
    monkeypatch.setattr("arrc_bt.record.folder_problem", lambda f: None)   # both saw it empty
    with pytest.raises(RecordError, match="another run is writing"):
        RunRecord(folder)


_WRITER = """
import sys, time
from arrc_bt.record import RunRecord
rec = RunRecord(sys.argv[1])
rec.plan({"goal": "g", "steps": []}, note="first")
print("ready", flush=True)
i = 0
while True:
    i += 1
    rec.event({"t": i, "event": "tick", "note": "x" * 200})
    rec.trace([i / 60.0] + [float(i)] * 12)
    if i % 50 == 0:
        rec.snapshot(f"--- tick {i} t={i / 60:.2f}s status=RUNNING\\n{{-}} Plan [RUNNING]")
        rec.plan({"goal": "g" * 100, "steps": []}, note=f"v{i}")
"""


def test_a_killed_run_leaves_whole_lines_valid_json_and_the_marker(tmp_path, capsys):
    folder = tmp_path / "r"
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(folder)], stdout=subprocess.PIPE, text=True,
                            cwd=ROOT)
    assert proc.stdout.readline().strip() == "ready"
    deadline = time.monotonic() + 20
    while (folder / "trace.csv").stat().st_size < 200_000 and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    events = (folder / "events.jsonl").read_text().splitlines()
    assert len(events) > 100 and all(json.loads(line)["event"] == "tick" for line in events)
    with (folder / "trace.csv").open(newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == TRACE_COLUMNS and all(len(r) == len(TRACE_COLUMNS) for r in rows)
    assert json.loads((folder / "plan.json").read_text())["versions"]
    assert (folder / MARKER).is_file() and not (folder / "summary.json").exists()
    code = cli.main(["render", str(folder)])
    out, err = capsys.readouterr()
    assert code == 0 and "status=RUNNING" in out and "incomplete" in err


def test_render_says_when_a_tick_is_past_the_end(tmp_path, capsys):
    rec = RunRecord(tmp_path / "r")
    rec.snapshot(_snapshot(0))
    rec.snapshot(_snapshot(120, "SUCCESS"))
    rec.finish({"ticks": 120})
    assert cli.main(["render", str(tmp_path / "r"), "--tick", "60"]) == 0
    out, err = capsys.readouterr()
    assert "tick 0 " in out and err == ""
    assert cli.main(["render", str(tmp_path / "r"), "--tick", "99999"]) == 0
    out, err = capsys.readouterr()
    assert "status=SUCCESS" in out and "--tick 99999 is past the end of this record (its last tick is 120)" in err
    assert cli.main(["render", str(tmp_path / "r"), "--tick", "-1"]) == 2


def test_the_first_stop_signal_interrupts_start_up_and_later_ones_are_ignored():
    stop = SignalStop()
    with stop_on_signals(stop):
        with pytest.raises(KeyboardInterrupt, match="stopped by SIGHUP"):
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(1)                              # the handler runs at the next bytecode boundary
        os.kill(os.getpid(), signal.SIGTERM)           # ignored while the first is handled
        time.sleep(0.05)
    assert stop.is_set() and stop.reason == "stopped by SIGHUP"
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL or callable(signal.getsignal(signal.SIGTERM))


def test_a_stop_signal_while_ticking_is_a_stop_request_not_an_exception():
    stop = SignalStop()
    with stop_on_signals(stop):
        assert not stop.is_set()                       # the runner polls it: it now takes stops itself
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)
    assert stop.is_set() and stop.reason == "stopped by SIGTERM"


def test_sigterm_mid_run_holds_the_arm_and_finishes_the_record(tmp_path):
    """The real command in the twin: SIGTERM once the trace grows; exit 1, summary INTERRUPTED, no marker."""
    folder = tmp_path / "r"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "arrc_bt.cli", "run", "--plan", str(PLAN), "--record",
                             str(folder), "--renderer", "tiny"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    trace = folder / "trace.csv"
    while time.monotonic() < deadline and proc.poll() is None:
        if trace.is_file() and trace.stat().st_size > 2000:
            break
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    assert "Traceback" not in err
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "INTERRUPTED" and "stopped by SIGTERM" in summary["reason"]
    assert not (folder / MARKER).exists()
    events = [json.loads(line) for line in (folder / "events.jsonl").read_text().splitlines()]
    assert any(e.get("event") == "interrupted" for e in events)

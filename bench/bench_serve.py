"""The station's speed: instruction → plan and tree on the page (warm), the live feed's update rate while the
twin runs, and the twin's real-time factor with and without a page attached.

Run: .venv/bin/python bench/bench_serve.py [--repeats 10] [--json FILE]

- **plan → page**: the station is warmed once (model, store, planner); then each instruction is typed into a real
  headless Chromium page (Debian's ``/usr/bin/chromium`` via Playwright) and timed from the click on Plan to the
  tree's SVG drawn; without chromium, the API call alone is timed (and the figure says so).
- **update rate**: tick messages a websocket client receives per wall-clock second while a plan runs in the twin
  (the station bounds it at ``--rate-hz``, 20 by default).
- **real-time factor**: simulated seconds per wall second of the tick loop (``summary.timings_s.execution_s``)
  for the same plan: run by ``run_task`` alone (the CLI's path), by the station with no page open, and by the
  station with a Chromium page drawing the tree, the plots and the log.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("ANONYMIZED_TELEMETRY", "False")

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
INSTRUCTIONS = ["pick up the screwdriver and place it on the tray", "put the bottle on the tray",
                "put the screwdriver on top of the box", "pick up the bottle"]
PLAN = {"goal": "down, up, wait, home", "steps": [
    {"action": "OPEN_GRIPPER", "params": {"width_mm": 80}},
    {"action": "MOVE_TO_POSE", "params": {"xyz_mm": [330, 0, 150], "speed_mm_s": 50}},
    {"action": "MOVE_TO_POSE", "params": {"xyz_mm": [330, 0, 320], "speed_mm_s": 50}},
    {"action": "WAIT", "params": {"duration_sec": 4}},
    {"action": "GO_HOME", "params": {"joint_speed_deg_s": 25}},
]}


def serve(station: Any) -> tuple[str, Any, threading.Thread]:
    import uvicorn

    from arrc_bt.serve.app import create_app

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(create_app(station), host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.05)
    return f"127.0.0.1:{port}", server, thread


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, max(0, round(q * (len(s) - 1))))]


def plan_to_page(host: str, repeats: int, browser: Any) -> dict[str, Any]:
    times = []
    if browser is None:
        import httpx

        with httpx.Client(base_url=f"http://{host}") as c:
            for i in range(repeats):
                t = time.perf_counter()
                c.post("/api/plan", json={"instruction": INSTRUCTIONS[i % len(INSTRUCTIONS)]}).raise_for_status()
                times.append(time.perf_counter() - t)
        return {"measured": "API call only (no chromium)", "p50_s": pct(times, 0.5), "p95_s": pct(times, 0.95)}
    page = browser.new_page()
    page.goto(f"http://{host}/")
    page.wait_for_selector("#conn.on")
    for i in range(repeats):
        page.evaluate("document.getElementById('tree').textContent = ''")
        page.fill("#instruction", INSTRUCTIONS[i % len(INSTRUCTIONS)])
        t = time.perf_counter()
        page.click("#plan")
        page.wait_for_selector("#tree svg g.node", timeout=60_000)
        times.append(time.perf_counter() - t)
    page.close()
    return {"measured": "click on Plan to the tree drawn, in Chromium", "n": repeats,
            "p50_s": round(pct(times, 0.5), 4), "p95_s": round(pct(times, 0.95), 4)}


def run_plan(station: Any, ws_host: str | None = None, page: Any = None) -> dict[str, Any]:
    """Run PLAN through the station; with ``ws_host``, count tick messages on a websocket meanwhile."""
    preview = station.preview(plan_text=json.dumps(PLAN))
    counts = {"tick": 0, "all": 0}
    stop = threading.Event()
    listener = None
    if ws_host is not None:
        from websockets.sync.client import connect

        def listen() -> None:
            with connect(f"ws://{ws_host}/ws", open_timeout=10) as ws:
                while not stop.is_set():
                    try:
                        msg = json.loads(ws.recv(timeout=0.5))
                    except TimeoutError:
                        continue
                    counts["all"] += 1
                    counts["tick"] += msg["type"] == "tick"

        listener = threading.Thread(target=listen, daemon=True)
        listener.start()
        time.sleep(0.5)
    t = time.perf_counter()
    station.start(preview["id"])
    station.wait()
    wall = time.perf_counter() - t
    stop.set()
    if listener is not None:
        listener.join(5)
    last = station.state()["last"]
    summary = json.loads((station.settings.runs / last["record"] / "summary.json").read_text())
    execution = summary["timings_s"].get("execution_s") or wall
    out = {"status": summary["status"], "sim_s": summary["sim_time_s"], "execution_s": execution,
           "rtf": round(summary["sim_time_s"] / execution, 3), "ticks": summary["ticks"]}
    if ws_host is not None:
        out["tick_messages_per_s"] = round(counts["tick"] / execution, 2)
        out["messages"] = counts["all"]
    return out


def run_alone(config: Any, runs: Path) -> dict[str, Any]:
    from arrc_bt.pipeline import RunOptions, run_task

    plan = runs / "bench-plan.json"
    plan.write_text(json.dumps(PLAN))
    out = run_task(config, RunOptions(plan_file=plan, record_dir=runs / f"alone-{time.time_ns()}"), say=lambda _: None)
    s = out.summary
    return {"status": s["status"], "sim_s": s["sim_time_s"], "execution_s": s["timings_s"]["execution_s"],
            "rtf": round(s["sim_time_s"] / s["timings_s"]["execution_s"], 3)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()

    from arrc_bt.config import load_config
    from arrc_bt.serve.station import Station, StationSettings

    config = load_config(None)
    runs = Path(tempfile.mkdtemp(prefix="arrc-bench-serve-"))
    station = Station(config, StationSettings(runs=runs, kb_store=runs / "kb-store"))   # a fresh store
    warm = station.warm()
    host, server, thread = serve(station)
    results: dict[str, Any] = {"warm_s": {k: round(v, 2) for k, v in warm.items()}}
    pw = browser = None
    if Path(CHROMIUM).exists():
        from playwright.sync_api import sync_playwright

        pw = sync_playwright().start()
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS, headless=True)
    try:
        results["plan_to_page"] = plan_to_page(host, args.repeats, browser)
        results["rtf_run_task_alone"] = run_alone(config, runs)
        results["rtf_station_no_page"] = run_plan(station)
        results["station_websocket_client"] = run_plan(station, ws_host=host)
        if browser is not None:
            page = browser.new_page()
            page.goto(f"http://{host}/")
            page.wait_for_selector("#conn.on")
            results["rtf_station_chromium_page"] = run_plan(station, ws_host=host)
            page.close()
    finally:
        if browser is not None:
            browser.close()
            pw.stop()
        server.should_exit = True
        thread.join(10)
    rtfs = {k: v["rtf"] for k, v in results.items() if isinstance(v, dict) and "rtf" in v}
    results["rtf_ratio_page_vs_alone"] = round(
        rtfs.get("rtf_station_chromium_page", rtfs["station_websocket_client"]) / rtfs["rtf_run_task_alone"], 3)
    results["cpu_count"] = os.cpu_count()
    text = json.dumps(results, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    return 0 if all(v.get("status", "SUCCESS") == "SUCCESS" for v in results.values() if isinstance(v, dict)) else 1


if __name__ == "__main__":
    sys.exit(main())

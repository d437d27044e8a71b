"""The station in a real browser: Debian's headless Chromium driven by Playwright, against ``arrc serve``'s app
served by uvicorn on loopback, with the twin running. Screenshots go to ``artifacts/serve/`` (ignored by git).

As an operator would: type an instruction and see its tree; paste a plan with a high-risk step, run it with
confirmation on and confirm the step; watch the statuses change; press Stop on a second page while the arm
moves down (the arm ends at the safe height); open the replay and move along the timeline.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path
from typing import Any

import pytest

CHROMIUM = Path("/usr/bin/chromium")
ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts" / "serve"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]

pytestmark = [
    pytest.mark.sim,
    pytest.mark.skipif(not CHROMIUM.exists(), reason="Debian's chromium is not installed (scripts/setup.sh --dev "
                                                     "installs it: apt-get install chromium)"),
]
playwright_sync = pytest.importorskip("playwright.sync_api")
uvicorn = pytest.importorskip("uvicorn")


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Any:
    from arrc_bt.config import load_config
    from arrc_bt.serve.app import create_app
    from arrc_bt.serve.station import Station, StationSettings

    # at real time, as `arrc serve` runs the twin: a Stop from a page lands mid-move as it would on the arm
    station = Station(load_config(None), StationSettings(runs=tmp_path_factory.mktemp("runs"), pace=1.0))
    station.warm()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    srv = uvicorn.Server(uvicorn.Config(create_app(station), host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not srv.started and time.monotonic() < deadline:
        time.sleep(0.05)
    assert srv.started, "uvicorn did not start"
    yield f"http://127.0.0.1:{port}", station
    station.stop()
    station.wait(30)
    srv.should_exit = True
    thread.join(10)


@pytest.fixture(scope="module")
def browser() -> Any:
    with playwright_sync.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS, headless=True)
        yield b
        b.close()


def shot(page: Any, name: str) -> None:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)


def test_operator_plans_runs_confirms_stops_and_replays(server: Any, browser: Any) -> None:
    url, station = server
    safe = station.config.robot.poses.safe_height_mm
    page = browser.new_page(viewport={"width": 1500, "height": 1000})
    page.goto(url)
    page.wait_for_selector("#conn.on", timeout=10_000)

    # an instruction: the retrieved entries and the tree it compiles to
    page.fill("#instruction", "pick up the screwdriver and place it on the tray")
    page.click("#plan")
    page.wait_for_selector("#tree svg g.node[data-name*='APPROACH_OBJECT']", timeout=30_000)
    assert page.locator("#hits tbody tr").count() >= 3
    hover = page.locator("#tree g.node[data-name*='DESCEND_TO_GRASP'] title").text_content()
    assert "Timeout" in hover and "Retry" in hover                        # guard parameters on hover
    shot(page, "1-reviewed")

    # a pasted plan whose high-risk step must be confirmed on the page
    page.click("#paste summary")
    page.fill("#plan-text", json.dumps({"goal": "open, go down, then wait", "steps": [
        {"action": "OPEN_GRIPPER", "params": {"width_mm": 80}},
        {"action": "MOVE_TO_POSE", "params": {"xyz_mm": [300, 0, 100], "speed_mm_s": 40}},   # clear below
        {"action": "WAIT", "params": {"duration_sec": 20}}]}))
    page.click("#validate")
    page.wait_for_selector("#tree g.node[data-flagged='yes'][data-name*='MOVE_TO_POSE']", timeout=10_000)
    assert "absolute target" in page.locator("#flagged").text_content()
    page.check("#confirm")
    other = browser.new_page(viewport={"width": 1500, "height": 1000})      # a second operator's page
    other.goto(url)
    other.wait_for_selector("#conn.on", timeout=10_000)
    page.click("#run")
    page.wait_for_selector("#question:not([hidden])", timeout=30_000)
    assert "MOVE_TO_POSE" in page.locator("#question-text").text_content()
    page.wait_for_selector("#tree g.node[data-status='SUCCESS'][data-name*='OPEN_GRIPPER']", timeout=10_000)
    shot(page, "2-confirm")
    page.click("#confirm-yes")

    # live: the leaf runs, the arm goes down; Stop from the other page while it moves
    page.wait_for_selector("#tree g.node[data-status='RUNNING'][data-name*='MOVE_TO_POSE']", timeout=20_000)
    page.wait_for_function(f"Number(document.getElementById('live-info').dataset.z) < {safe - 60}",
                           timeout=60_000)
    other.click("#stop")
    shot(page, "3-stopping")
    page.wait_for_selector("#message[data-done]", timeout=60_000)
    assert page.locator("#message").get_attribute("data-done") == "INTERRUPTED"
    assert station.wait(30)
    record = station.state()["last"]["record"]
    last = (station.settings.runs / record / "trace.csv").read_text().splitlines()[-1].split(",")
    assert float(last[3]) >= safe - 2.0                                # the arm ended at the safe height
    page.wait_for_function(f"Number(document.getElementById('live-info').dataset.z) >= {safe - 2}",
                           timeout=10_000)
    events = page.locator("#events").text_content()
    assert "stop_retreat" in events and "action_cancel" in events
    recorded = [json.loads(line) for line in (station.settings.runs / record / "events.jsonl").read_text().splitlines()]
    assert [e["action"] for e in recorded if e["event"] == "action_cancel"] == ["MOVE_TO_POSE"]   # mid-move
    shot(page, "4-stopped")
    other.close()

    # replay: the timeline, the tree at each snapshot, coverage
    page.click(".tabs button[data-tab='replay']")
    page.wait_for_selector(f"#records option[value='{record}']", state="attached", timeout=10_000)
    page.select_option("#records", record)
    page.click("#open")
    page.wait_for_selector("#r-tree svg g.node", timeout=20_000)
    n = int(page.locator("#timeline").get_attribute("max"))
    assert n >= 2
    ticks = []
    for i in range(n + 1):
        page.locator("#timeline").evaluate(f"(el) => {{ el.value = {i}; el.dispatchEvent(new Event('input')); }}")
        ticks.append(int(page.locator("#r-at").get_attribute("data-tick")))
    assert ticks == sorted(set(ticks)), ticks                      # each position a later tick
    assert page.locator("#r-tree g.node[data-status='INVALID']").count() >= 1
    assert "never reached" in page.locator("#coverage-summary").text_content()
    assert page.locator("#r-events li[data-event='interrupted']").count() == 1
    shot(page, "5-replay")
    page.close()

"""The station's API (Starlette's TestClient against the real station): review, validation, one run at a time,
a safe Stop, record paths, the token, and secrets that never reach the page."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("starlette")
pytest.importorskip("httpx")

from starlette.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from arrc_bt.config import load_config
from arrc_bt.serve import security
from arrc_bt.serve.app import create_app
from arrc_bt.serve.station import Station, StationSettings

BASE = "http://127.0.0.1:8765"
WS = "ws://127.0.0.1:8765/ws"
SECRET = "sk-test-SERVE-never-on-the-page-0123456789"
INSTRUCTION = "pick up the screwdriver and place it on the tray"
EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "plans"


def down_and_wait_plan(goal: str = "go down slowly, then wait") -> str:
    """A high-risk straight move down (MOVE_TO_POSE is always flagged), then a long wait: a run that is still
    moving, below the safe height, when the test stops it."""
    return json.dumps({"goal": goal, "steps": [
        {"action": "MOVE_TO_POSE", "params": {"xyz_mm": [300, 0, 140], "speed_mm_s": 50}},   # clear below
        {"action": "WAIT", "params": {"duration_sec": 20}},
    ]})


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Any:
    os.environ["ARRC_TEST_API_KEY"] = SECRET          # a credential in the station's environment
    try:
        st = Station(load_config(None), StationSettings(runs=tmp_path_factory.mktemp("runs")))
        st.warm()
        yield st
        st.stop()
        st.wait(30)
    finally:
        os.environ.pop("ARRC_TEST_API_KEY", None)


@pytest.fixture(scope="module")
def client(station: Any) -> TestClient:
    return TestClient(create_app(station), base_url=BASE)


def test_an_instruction_is_reviewed_retrieval_prompt_plan_and_tree(client: TestClient) -> None:
    r = client.post("/api/plan", json={"instruction": INSTRUCTION})
    assert r.status_code == 200
    p = r.json()
    assert p["valid"] and p["id"] and not p["errors"]
    assert p["hits"] and all(0 < h["score"] < 2 for h in p["hits"])
    assert any(h["kind"] == "template" for h in p["hits"])
    assert "screwdriver" in p["prompt"]
    assert p["tree"]["name"] == "ARRC task" and p["tree"]["kind"] == "selector"
    leaves = _leaves(p["tree"])
    assert [n for n in leaves if "APPROACH_OBJECT" in n] and all(n.startswith(("[", "Retreat", "Task")) for n in leaves)
    assert [s["action"] for s in p["plan"]["steps"]][:1] == ["OPEN_GRIPPER"]


def test_a_refused_plan_shows_every_validator_error_and_cannot_run(client: TestClient) -> None:
    r = client.post("/api/plan", json={"plan": (EXAMPLES / "invalid_overspeed.json").read_text()})
    p = r.json()
    assert r.status_code == 200 and p["valid"] is False and p["id"] is None and p["tree"] is None
    assert any("max_tcp_speed_mm_s" in e for e in p["errors"]) and any("gripper_max_force" in e for e in p["errors"])
    r = client.post("/api/run", json={"preview": "p999"})
    assert r.status_code == 404 and "only a validated plan can run" in r.json()["error"]


def test_a_valid_pasted_plan_flags_its_high_risk_steps(client: TestClient) -> None:
    p = client.post("/api/plan", json={"plan": down_and_wait_plan()}).json()
    assert p["valid"]
    assert [f["step"] for f in p["flagged"]] == [1] and "absolute target" in p["flagged"][0]["risks"][0]


@pytest.mark.parametrize(("body", "status", "words"), [
    (b"not json", 400, "not JSON"), (b"[1, 2]", 400, "JSON object"),
    (json.dumps({"instruction": "   "}).encode(), 400, "instruction: empty"),
    (json.dumps({"instruction": "x", "scene": "moon"}).encode(), 400, "scene 'moon': unknown"),
])
def test_bad_requests_get_a_one_line_error(client: TestClient, body: bytes, status: int, words: str) -> None:
    r = client.post("/api/plan", content=body, headers={"content-type": "application/json"})
    assert r.status_code == status
    assert words in r.json()["error"] and "\n" not in r.json()["error"]


@pytest.mark.sim
def test_one_run_at_a_time_and_stop_retreats_to_the_safe_height(client: TestClient, station: Any) -> None:
    safe = station.config.robot.poses.safe_height_mm
    p = client.post("/api/plan", json={"plan": down_and_wait_plan()}).json()
    with client.websocket_connect(WS) as ws:
        r = client.post("/api/run", json={"preview": p["id"], "confirm": False})
        assert r.status_code == 200 and r.json()["run"]["id"]
        run_id = r.json()["run"]["id"]
        second = client.post("/api/run", json={"preview": p["id"]})
        assert second.status_code == 409 and "already active" in second.json()["error"]
        low = _until(ws, lambda m: m["type"] == "tick" and m["tcp_mm"][2] < safe - 60, 60)
        assert "MOVE_TO_POSE" in low["step"]            # stopped mid-move, below the safe height
        stopped = client.post("/api/stop").json()
        assert stopped["stopped"] is True
        done = _until(ws, lambda m: m["type"] == "done" and m["record"] == run_id, 60)
    assert done["status"] == "INTERRUPTED" and "stopped by the operator" in done["reason"]
    assert station.wait(30)
    folder = station.settings.runs / done["record"]
    last = (folder / "trace.csv").read_text().splitlines()[-1].split(",")
    assert float(last[3]) >= safe - 2.0                  # the TCP ended at the safe height
    events = [json.loads(line) for line in (folder / "events.jsonl").read_text().splitlines()]
    kinds = [e["event"] for e in events]
    assert kinds.index("interrupted") < kinds.index("stop_retreat")
    assert [e for e in events if e["event"] == "stop_retreat"][-1]["result"] == "SUCCESS"
    replay = client.get(f"/api/records/{done['record']}").json()
    assert replay["summary"]["status"] == "INTERRUPTED"
    assert replay["coverage"]["leaves"]["never"] >= 1 and replay["timeline"][-1]["changed"]
    assert client.post("/api/stop").json()["stopped"] is False        # nothing to stop: harmless


@pytest.mark.parametrize("name", ["..", "../etc", "%2e%2e", "..%2f..%2fetc", ".reviewed", "a b", "%2Fetc"])
def test_records_only_from_the_runs_folder(client: TestClient, name: str) -> None:
    r = client.get(f"/api/records/{name}")
    assert r.status_code in (403, 404)
    assert "root:" not in r.text


def test_record_folder_refuses_paths_and_links_out(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    (runs / "ok").mkdir(parents=True)
    outside = tmp_path / "secret"
    outside.mkdir()
    (runs / "link").symlink_to(outside)
    assert security.record_folder(runs, "ok") == (runs / "ok").resolve()
    for bad in ("..", "../secret", "/etc", "ok/..", "link"):
        with pytest.raises(PermissionError):
            security.record_folder(runs, bad)
    with pytest.raises(FileNotFoundError):
        security.record_folder(runs, "missing")


def test_binding_beyond_loopback_needs_a_token() -> None:
    assert security.check_bind("127.0.0.1", None) is None and security.check_bind("::1", None) is None
    assert security.check_bind("localhost", None) is None
    assert "--token" in security.check_bind("0.0.0.0", None)
    assert "--token" in security.check_bind("192.168.1.10", None)
    assert security.check_bind("0.0.0.0", "long-enough-token") is None
    assert "at least 8" in security.check_bind("0.0.0.0", "short")


def test_arrc_serve_refuses_a_public_bind_without_token(capsys: pytest.CaptureFixture[str]) -> None:
    from arrc_bt.cli import main

    assert main(["serve", "--host", "0.0.0.0"]) == 2
    err = capsys.readouterr().err
    assert "--host 0.0.0.0" in err and "--token" in err and "Traceback" not in err


@pytest.mark.parametrize("pace", ["-1", "nan", "5000"])
def test_arrc_serve_refuses_a_pace_out_of_range(capsys: pytest.CaptureFixture[str], pace: str) -> None:
    from arrc_bt.cli import main

    assert main(["serve", "--pace", pace]) == 2
    assert f"--pace {float(pace):g}: out of range [0, 1000]" in capsys.readouterr().err


def test_with_a_token_every_call_needs_it(station: Any) -> None:
    token = "a-long-station-token"
    c = TestClient(create_app(station, token=token, loopback=False), base_url="http://10.0.0.2:8765")
    assert c.get("/api/state").status_code == 403
    assert c.get("/api/state", headers={"X-ARRC-Token": "wrong-token-xx"}).status_code == 403
    assert c.get("/api/state", headers={"X-ARRC-Token": token}).status_code == 200
    assert c.post("/api/stop").status_code == 403
    r = c.get(f"/?token={token}", follow_redirects=False)
    assert r.status_code == 303 and security.TOKEN_COOKIE in r.headers["set-cookie"]
    c.cookies.set(security.TOKEN_COOKIE, token)
    assert c.get("/api/state").status_code == 200
    c.cookies.clear()
    with pytest.raises(WebSocketDisconnect) as closed, c.websocket_connect("ws://10.0.0.2:8765/ws") as ws:
        ws.receive_text()
    assert closed.value.code == 1008
    with c.websocket_connect(f"ws://10.0.0.2:8765/ws?token={token}") as ws:
        assert json.loads(ws.receive_text())["type"] == "state"


def test_a_loopback_station_refuses_foreign_hosts_and_origins(station: Any) -> None:
    c = TestClient(create_app(station), base_url="http://evil.example:8765")
    assert c.get("/api/state").status_code == 403                          # DNS rebinding
    local = TestClient(create_app(station), base_url=BASE)
    with pytest.raises(WebSocketDisconnect), \
            local.websocket_connect(WS, headers={"origin": "http://evil.example"}) as ws:
        ws.receive_text()
    with local.websocket_connect(WS, headers={"origin": BASE}) as ws:
        assert json.loads(ws.receive_text())["type"] == "state"


@pytest.mark.sim
def test_a_look_goes_live_and_no_secret_ever_reaches_the_page(client: TestClient, station: Any) -> None:
    """A plan that looks for the tray: the page gets the world model and the camera image with the tray's tag
    outlined; a secret in the instruction and in the plan's goal never reaches it."""
    seen: list[str] = []
    p = client.post("/api/plan", json={"instruction": f"pick up the screwdriver {SECRET}"})
    seen.append(p.text)
    pasted = client.post("/api/plan", json={"plan": json.dumps({"goal": f"look for the tray {SECRET}", "steps": [
        {"action": "SCAN_AREA", "params": {"target": "tray"}}]})})
    seen.append(pasted.text)
    assert pasted.json()["valid"]
    with client.websocket_connect(WS) as ws:
        run_id = client.post("/api/run", json={"preview": pasted.json()["id"]}).json()["run"]["id"]
        while True:
            text = ws.receive_text()
            seen.append(text)
            m = json.loads(text)
            if m["type"] == "done" and m["record"] == run_id:     # a page's catch-up may hold the last run's end
                break
    station.wait(30)
    messages = [json.loads(t) for t in seen[2:]]
    assert messages[-1]["status"] == "SUCCESS", messages[-1]
    images = [m for m in messages if m["type"] == "image"]
    assert images and "tray" in [t["label"] for m in images for t in m["tags"]]
    world = [m for m in messages if m["type"] == "world" and m["rows"]]
    assert world and {"label", "position_mm", "confidence", "stale"} <= set(world[-1]["rows"][0])
    name = station.state()["last"]["record"]
    assert SECRET in (station.settings.runs / name / "plan.json").read_text()     # the record keeps what ran
    replay = client.get(f"/api/records/{name}")
    assert replay.json()["world"][0]["rows"]                                     # world.jsonl, through the schema
    seen += [client.get("/api/state").text, client.get("/api/records").text, replay.text]
    assert not [s for s in seen if SECRET in s]
    assert any("[redacted]" in s for s in seen)


def _leaves(tree: dict[str, Any]) -> list[str]:
    if not tree["children"]:
        return [tree["name"]]
    return [n for c in tree["children"] for n in _leaves(c)]


def _until(ws: Any, pred: Any, timeout_s: float) -> dict[str, Any]:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = json.loads(ws.receive_text())
        if pred(m):
            return m
    raise AssertionError(f"no such message within {timeout_s} s")


def test_the_camera_image_goes_out_with_the_decoded_tags_outlined(station: Any) -> None:
    import base64

    import cv2
    import numpy as np

    from arrc_bt.perception import TagPerception
    from arrc_bt.ports import Frame, Intrinsics
    from arrc_bt.serve.live import image_message
    from arrc_bt.tags import tag_image

    perception = TagPerception.from_config(station.config)
    tag_id, spec = sorted(perception.tags.items())[0]
    color = np.full((480, 640, 3), 255, np.uint8)
    color[140:250, 300:410] = tag_image(tag_id, px_per_module=10, margin_modules=1)[..., None]   # 110 px square
    frame = Frame(color, np.full((480, 640), 0.4, np.float32), Intrinsics(640, 480, 600, 600, 320, 240), stamp=2.5)
    m = image_message(frame, 7, perception)
    assert (m["tick"], m["t"], m["width"], m["height"]) == (7, 2.5, 640, 480)
    assert [(t["id"], t["label"]) for t in m["tags"]] == [(tag_id, spec.label)]
    corners = np.array(m["tags"][0]["corners"])
    assert corners.shape == (4, 2) and corners[:, 0].min() >= 300 and corners[:, 0].max() <= 410
    decoded = cv2.imdecode(np.frombuffer(base64.b64decode(m["jpeg"]), np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == (480, 640, 3)


def test_replan_plans_the_instruction_again_and_a_pasted_plan_cannot(client: TestClient) -> None:
    first = client.post("/api/plan", json={"instruction": INSTRUCTION}).json()
    again = client.post("/api/replan", json={"preview": first["id"]})
    assert again.status_code == 200 and again.json()["valid"] and again.json()["id"] != first["id"]
    pasted = client.post("/api/plan", json={"plan": down_and_wait_plan()}).json()
    r = client.post("/api/replan", json={"preview": pasted["id"]})
    assert r.status_code == 400 and "no instruction" in r.json()["error"]


@pytest.mark.sim
def test_a_filmed_run_replays_its_video_and_only_its_video(client: TestClient, station: Any) -> None:
    plan = {"goal": "open the gripper", "steps": [{"action": "OPEN_GRIPPER", "params": {"width_mm": 60}}]}
    p = client.post("/api/plan", json={"plan": json.dumps(plan)}).json()
    run_id = client.post("/api/run", json={"preview": p["id"], "film": True}).json()["run"]["id"]
    assert station.wait(60)
    replay = client.get(f"/api/records/{run_id}").json()
    assert replay["videos"] == ["run.mp4"] and replay["summary"]["status"] == "SUCCESS"
    video = client.get(f"/api/records/{run_id}/run.mp4")
    assert video.status_code == 200 and video.headers["content-type"] == "video/mp4" and len(video.content) > 1000
    for other in ("summary.json", "events.jsonl", "..%2Fsummary.json", ".run.mp4"):
        assert client.get(f"/api/records/{run_id}/{other}").status_code in (403, 404)


@pytest.mark.sim
def test_stop_while_a_confirmation_waits_ends_the_run_without_moving(client: TestClient, station: Any) -> None:
    p = client.post("/api/plan", json={"plan": down_and_wait_plan()}).json()
    with client.websocket_connect(WS) as ws:
        run_id = client.post("/api/run", json={"preview": p["id"], "confirm": True}).json()["run"]["id"]
        asked = _until(ws, lambda m: m["type"] == "state" and m["question"], 60)
        assert "MOVE_TO_POSE" in asked["question"]["question"]
        assert client.post("/api/confirm", json={"question": "q-other", "yes": True}).status_code == 409
        client.post("/api/stop")
        done = _until(ws, lambda m: m["type"] == "done" and m["record"] == run_id, 60)
    assert done["status"] == "INTERRUPTED"
    assert station.wait(30)
    events = [json.loads(line) for line in (station.settings.runs / run_id / "events.jsonl").read_text().splitlines()]
    assert not [e for e in events if e["event"] == "action_start" and e["action"] == "MOVE_TO_POSE"]

"""A pitched pick on the twin: the screwdriver 30 mm deeper under the shelf than in ``occluded_screwdriver``,
where the gripper body or the camera housing meets the plate at every top-down grasp. The tool tilts about the
jaw axis instead, and the handle is lifted, held by friction (PyBullet contacts, judged by ground truth).

The scene is added only in a copy of ``config/`` (one scene file)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from arrc_bt.config import load_config
from arrc_bt.pipeline import RunOptions, Session
from arrc_bt.plan import validate
from arrc_bt.success import JudgeInputs, judge

pytestmark = pytest.mark.sim
ROOT = Path(__file__).resolve().parent.parent

#: occluded_screwdriver's shelf, with the screwdriver 30 mm deeper along its axis (yaw 125 deg)
SCENE = """description: the screwdriver's handle front only 15 mm outside a shelf's plate
fixed:
  - {object: shelf, xy_mm: [472.9, 35.9], yaw_deg: 35.0}
  - {object: screwdriver, xy_mm: [433.9, 91.6], yaw_deg: 125.0}
  - {object: tray, xy_mm: [460.0, -220.0], yaw_deg: 0.0}
"""

STEPS = [
    ("OPEN_GRIPPER", {}),
    ("SCAN_AREA", {"target": "screwdriver", "retries": 0}),
    ("APPROACH_OBJECT", {"target": "screwdriver", "hover_mm": 100}),
    ("DESCEND_TO_GRASP", {"target": "screwdriver", "speed_mm_s": 30}),
    ("CLOSE_GRIPPER", {"force_sdk": 50}),
    ("RETREAT_Z", {"distance_mm": 100, "speed_mm_s": 60}),
]


def test_a_pitched_grasp_takes_the_handle_beside_the_plate_and_holds_it(tmp_path):
    folder = tmp_path / "config"
    shutil.copytree(ROOT / "config", folder)
    (folder / "scenes" / "shelf_deeper.yaml").write_text(SCENE, encoding="utf-8")
    cfg = load_config(folder)
    s = Session.open(cfg, RunOptions(scene="shelf_deeper", record_dir=tmp_path / "run"))
    try:
        plan = validate({"goal": "pick up the screwdriver",
                         "steps": [{"action": a, "params": p} for a, p in STEPS]}, cfg)
        status = s.runner(s.compile(plan)).run(max_ticks=s.max_ticks()).status
        events = s.context.events
        verdict = judge([{"holding": {"object": "screwdriver"}}],
                        JudgeInputs(truth=s.cell.ground_truth, objects=s.executor.objects, world=s.context.world,
                                    tcp=s.executor.tcp(), now=s.executor.now(), settings=cfg.success))
    finally:
        s.close()
    assert str(status) in ("SUCCESS", "Status.SUCCESS"), [f.reason for f in s.context.failures]
    chosen = [e.get("source", "") for e in events.of_kind("grasp_alternative")] + \
        [e.get("grasp", "") for e in events.of_kind("grasp_recovered")]
    assert any("pitched" in c for c in chosen), chosen                # no top-down grasp cleared the plate
    assert verdict.ok, verdict                                        # in the hand, off the table, lifted

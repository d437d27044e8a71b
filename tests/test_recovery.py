"""Recovery in the twin: a grasp that fails in real physics is re-observed and regrasped inside the step, before
the planner hears of it, and every message names the object that was grasped. Then the cube is stacked on the
box and judged by ground truth (resting on its lid). One run of the ``stacking`` scene (about 25 s of sim)."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.pipeline import RunOptions, Session
from arrc_bt.plan import validate
from arrc_bt.success import JudgeInputs, judge

pytestmark = pytest.mark.sim
CFG = load_config()
NUDGE_MM = 60.0      # along the pads' width: the cube leaves the jaws' path entirely (pads 24 mm, cube 45 mm)

STEPS = [
    ("OPEN_GRIPPER", {}),
    ("SCAN_AREA", {"target": "cube", "retries": 0}),
    ("APPROACH_OBJECT", {"target": "cube", "hover_mm": 100}),
    ("DESCEND_TO_GRASP", {"target": "cube", "speed_mm_s": 30}),
    ("CLOSE_GRIPPER", {"force_sdk": 50}),
    ("RETREAT_Z", {"distance_mm": 120, "speed_mm_s": 80}),
    ("PLACE_ON", {"target": "box", "clearance_mm": 10}),
    ("OPEN_GRIPPER", {}),
]


@pytest.fixture(scope="module")
def nudged_run(tmp_path_factory):
    """The cube is pushed aside while the gripper descends on it (a bump, a mis-estimate: the world is not where
    the last look put it): the first close meets nothing."""
    s = Session.open(CFG, RunOptions(scene="stacking", record_dir=tmp_path_factory.mktemp("recovery") / "run"))
    truth, nudged = s.cell.ground_truth, []

    def nudge(event: dict) -> None:
        if event["event"] != "move" or event.get("what") != "descend to grasp cube" or nudged:
            return
        body = truth.body_id("cube")
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=truth._c)
        tcp_x = kin.fk(s.cell.arm.joint_positions(), CFG.gripper.tcp_offset_mm)[:3, 0]
        shift = np.array([tcp_x[0], tcp_x[1], 0.0]) / np.linalg.norm(tcp_x[:2]) * NUDGE_MM / 1000.0
        pb.resetBasePositionAndOrientation(body, np.asarray(pos) + shift, orn, physicsClientId=truth._c)
        nudged.append(truth.object_T("cube")[:3, 3])

    s.context.events.subscribe(nudge)
    try:
        plan = validate({"goal": "stack the cube on the box",
                         "steps": [{"action": a, "params": p} for a, p in STEPS]}, CFG)
        status = s.runner(s.compile(plan)).run(max_ticks=s.max_ticks()).status
        verdict = judge([{"resting_on": {"object": "cube", "surface": "box"}}],
                        JudgeInputs(truth=truth, objects=s.executor.objects, world=s.context.world,
                                    tcp=s.executor.tcp(), now=s.executor.now(), settings=CFG.success))
        yield status, s.context, nudged, verdict
    finally:
        s.close()


def test_a_grasp_that_meets_nothing_is_regrasped_within_the_step(nudged_run):
    status, context, nudged, _ = nudged_run
    assert nudged, "the descent never started"
    regrasps = context.events.of_kind("regrasp")
    assert regrasps and regrasps[0]["target"] == "cube"
    assert "nothing held" in regrasps[0]["reason"]
    grasps = context.events.of_kind("grasp")
    assert grasps and grasps[-1]["target"] == "cube"
    assert context.events.of_kind("observe")[-1]["t"] > regrasps[0]["t"]       # it looked again before regrasping
    assert str(status) in ("SUCCESS", "Status.SUCCESS"), [f.reason for f in context.failures]
    assert not context.failures or all("box" not in f.reason for f in context.failures)


def test_the_regrasped_cube_ends_resting_on_the_box(nudged_run):
    _, context, _, verdict = nudged_run
    assert verdict.ok, verdict
    stand = context.events.of_kind("place_stability")
    assert stand and stand[-1]["stands"] and stand[-1]["held"] == "cube" and stand[-1]["target"] == "box"

"""``arrc run`` end to end, tick by tick in the PyBullet cell: the paper's tasks and its adaptive flow.

Every outcome is judged by the simulator's ground truth (where the objects really are), never by the tree's
own word. These are the slowest tests of the suite (each one simulates a task of 10-70 s).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from py_trees.common import Status

from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.pipeline import RunOptions, Session, run_task
from arrc_bt.plan import validate
from arrc_bt.record import load_snapshots, snapshot_at

pytestmark = pytest.mark.sim
CFG = load_config()
EXAMPLES = CFG.root.parent / "examples" / "plans"


def session(tmp_path, scene: str = "default", **kw) -> Session:
    return Session.open(CFG, RunOptions(scene=scene, record_dir=tmp_path / "run", **kw))


def plan(*steps) -> object:
    return validate({"goal": "test", "steps": [{"action": a, "params": p} for a, p in steps]}, CFG)


def leaf(task, prefix: str):
    (node,) = [n for n in task.root.iterate() if n.name.startswith(prefix)]
    return node


def test_scan_finds_every_tag_of_the_default_scene(tmp_path):
    s = session(tmp_path)
    try:
        task = s.compile(plan(("SCAN_AREA", {"strategy": "horizontal", "retries": 0})))
        result = s.runner(task).run(max_ticks=s.max_ticks())
        assert result.status == "SUCCESS"
        truth = s.cell.ground_truth
        tagged = {label for label in truth.labels() if truth.spec(label).tag is not None}
        seen = set(s.context.world.labels())
        assert seen == tagged
        for label in seen:
            est = s.context.world.estimate(label, s.cell.clock.now())
            err = np.linalg.norm(est.position - truth.tag_world_pose(label)[:3, 3])
            assert err < 3.0, (label, err)
    finally:
        s.close()


def test_approach_reaches_the_hover_pose_measured_from_ground_truth(tmp_path):
    s = session(tmp_path)
    try:
        task = s.compile(plan(("SCAN_AREA", {"target": "box", "retries": 0}),
                              ("APPROACH_OBJECT", {"target": "box", "hover_mm": 120})))
        assert s.runner(task).run(max_ticks=s.max_ticks()).status == "SUCCESS"
        truth = s.cell.ground_truth
        spec = truth.spec("box")
        true_grasp = truth.object_T("box") @ spec.grasp_in_object()
        tcp = kin.fk(s.cell.arm.joint_positions(), CFG.gripper.tcp_offset_mm)
        hover_error = tcp[:3, 3] - (true_grasp[:3, 3] + [0.0, 0.0, 120.0])
        assert np.linalg.norm(hover_error) < 3.0, hover_error
        jaw, true_jaw = tcp[:3, 1], true_grasp[:3, 1]        # the jaws close along the TCP y axis
        assert abs(float(jaw @ true_jaw)) > math.cos(math.radians(3.0))
    finally:
        s.close()


def test_the_approach_ends_above_the_grasp_the_descent_will_use(tmp_path):
    """cluttered seed 68: the look from the hover maps a neighbour the sweep did not see, and the grasp moves 57 mm
    along the handle. The approach hovers again over the new grasp (it used to stop over the old one, and the
    descent would have come down sideways)."""
    s = session(tmp_path, scene="cluttered", seed=68)
    try:
        task = s.compile(plan(("SCAN_AREA", {"target": "screwdriver"}),
                              ("APPROACH_OBJECT", {"target": "screwdriver", "hover_mm": 100})))
        assert s.runner(task).run(max_ticks=s.max_ticks()).status == "SUCCESS"
        grasp = s.context.state.target("screwdriver").grasp
        tcp = kin.fk(s.cell.arm.joint_positions(), CFG.gripper.tcp_offset_mm)
        assert np.linalg.norm(tcp[:2, 3] - grasp[:2, 3]) < CFG.robot.executor.approach_tolerance_mm
        assert s.context.events.of_kind("approach_regrasp")
    finally:
        s.close()


def test_pick_and_place_puts_the_screwdriver_in_the_tray(tmp_path):
    outcome = run_task(CFG, RunOptions(plan_file=EXAMPLES / "screwdriver_to_tray.json", record_dir=tmp_path / "r"),
                       say=lambda line: None)
    assert outcome.success, outcome.reason
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["success"] and summary["safety"]["violations"] == []
    assert summary["safety"]["peak_tcp_speed_mm_s"] <= CFG.limits.max_tcp_speed_mm_s * 1.05
    assert summary["safety"]["peak_joint_speed_deg_s"] <= CFG.limits.max_joint_speed_deg_s * 1.05
    screwdriver = summary["ground_truth"]["screwdriver"]["position_mm"]
    tray = summary["ground_truth"]["tray"]["position_mm"]
    assert math.dist(screwdriver[:2], tray[:2]) < 120
    # What the arm believed stands on the table is kept for the reviewer, and it saw the bottle standing there.
    hm = summary["height_map"]
    assert hm["files"] == ["height_map.npz", "height_map.png"] and hm["known_fraction"] > 0.5
    bottle = summary["ground_truth"]["bottle"]["position_mm"]
    assert math.dist(hm["tallest_mm"]["xy"], bottle[:2]) < 40 and hm["tallest_mm"]["top_z"] > 150
    saved = np.load(tmp_path / "r" / "height_map.npz")
    assert saved["known"].any()


def test_occluded_screwdriver_sweep_fails_arc_finds_it_then_the_grasp(tmp_path):
    s = session(tmp_path, scene="occluded_screwdriver")
    try:
        steps = json.loads((EXAMPLES / "screwdriver_to_tray.json").read_text())["steps"]
        steps[0]["params"]["retries"] = 0
        task = s.compile(validate({"goal": "occluded", "steps": steps}, CFG))
        runner = s.runner(task)
        horizontal, arc = leaf(task, "[1] SCAN_HORIZONTAL"), leaf(task, "[1] SCAN_ARC")
        finished = {}
        status = Status.RUNNING
        while status == Status.RUNNING and runner.tick_count < s.max_ticks():
            status = runner.tick()
            for name, node in (("horizontal", horizontal), ("arc", arc)):
                if name not in finished and node.status in (Status.SUCCESS, Status.FAILURE):
                    finished[name] = (runner.tick_count, node.status)
        assert finished["horizontal"][1] == Status.FAILURE
        assert finished["arc"][1] == Status.SUCCESS
        assert finished["horizontal"][0] < finished["arc"][0]
        grasps = s.context.events.of_kind("grasp")
        assert grasps and grasps[0]["target"] == "screwdriver"
        assert status == Status.SUCCESS
        assert s.context.events.of_kind("extract"), "drawn out from under the shelf before rising"
        assert s.cell.ground_truth.in_tray("screwdriver")
        assert s.cell.ground_truth.tilt_deg("screwdriver") < 20.0      # lying flat, not flipped by the shelf
    finally:
        s.close()


def test_a_missing_object_is_replanned_then_reported_not_found_with_the_arm_retreated(tmp_path):
    outcome = run_task(CFG, RunOptions(instruction="pick up the cup and place it on the tray",
                                       record_dir=tmp_path / "r"), say=lambda line: None)
    s = outcome.summary
    assert not outcome.success
    assert 1 <= s["replans"] <= CFG.robot.defaults.max_replans
    assert "cannot be found" in outcome.reason and "cup" in outcome.reason
    trace = np.genfromtxt(tmp_path / "r" / "trace.csv", delimiter=",", names=True)
    assert trace["tcp_z_mm"][-1] >= CFG.robot.poses.safe_height_mm - 5.0


def test_interrupting_a_move_stops_the_arm_and_keeps_the_record(tmp_path):
    lines = []

    def say(line: str) -> None:
        lines.append(line)
        if "DESCEND_TO_GRASP" in line and "tick" in line:
            raise KeyboardInterrupt

    outcome = run_task(CFG, RunOptions(plan_file=EXAMPLES / "place_bottle_on_tray.json", record_dir=tmp_path / "r"),
                       say=say)
    assert not outcome.success and outcome.summary["status"] == "INTERRUPTED"
    folder = tmp_path / "r"
    for name in ("plan.json", "prompt.txt", "snapshots.txt", "events.jsonl", "trace.csv", "summary.json"):
        assert (folder / name).stat().st_size > 0, name
    events = [json.loads(line)["event"] for line in (folder / "events.jsonl").read_text().splitlines()]
    assert "interrupted" in events and "action_cancel" in events


def test_interrupt_holds_the_arm_still(tmp_path):
    s = session(tmp_path)
    try:
        task = s.compile(plan(("MOVE_TO_POSE", {"xyz_mm": [450, 150, 250], "speed_mm_s": 120})))
        runner = s.runner(task)
        for _ in range(40):                       # well into the move
            runner.tick()
        q_before = s.cell.arm.joint_positions()
        task.root.stop(Status.INVALID)
        s.executor.hold()
        for _ in range(30):
            s.cell.advance(runner.period_s)
        drift = np.degrees(np.abs(s.cell.arm.joint_positions() - q_before)).max()
        assert drift < 1.0, drift                  # stopped within the servo's braking distance
    finally:
        s.close()


def test_the_record_replays_exactly_what_was_shown_live(tmp_path):
    s = session(tmp_path)
    try:
        task = s.compile(plan(("SCAN_AREA", {"target": "box", "strategy": "horizontal", "retries": 0}),
                              ("GO_HOME", {})))
        runner = s.runner(task)
        runner.run(max_ticks=s.max_ticks())
        s.record.finish({})
        replayed = load_snapshots(s.record.folder)
        assert [(t, text) for t, _, text in replayed] == [(snap.tick, snap.text) for snap in runner.snapshots]
        middle = runner.snapshots[len(runner.snapshots) // 2]
        assert snapshot_at(s.record.folder, middle.tick) == middle.text
        assert snapshot_at(s.record.folder, middle.tick + 1) in (middle.text, *[x.text for x in runner.snapshots])
    finally:
        s.close()


def test_an_arm_fault_mid_move_stops_the_plan_and_the_retreat_rises_to_safe_height(tmp_path):
    s = session(tmp_path)
    try:
        task = s.compile(plan(("OPEN_GRIPPER", {"width_mm": 60}),
                              ("MOVE_TO_POSE", {"xyz_mm": [450, 150, 150], "speed_mm_s": 100, "retries": 2}),
                              ("GO_HOME", {})))
        runner = s.runner(task)
        while not any(e.get("what") == "move to pose" for e in s.context.events.of_kind("move")):
            runner.tick()
        for _ in range(30):
            runner.tick()
        width = s.cell.gripper.state().width_mm
        q = s.cell.arm.joint_positions()
        s.cell.arm.command_joints(q + 0.5)            # a setpoint jump the controller rejects: arm fault
        assert s.cell.arm.fault()
        result = runner.run(max_ticks=s.max_ticks())
        assert result.status == "FAILURE" and "arm fault" in result.reason
        kinds = [v["kind"] for v in s.monitor.report()["violations"]]
        assert "arm_fault" in kinds
        assert s.context.events.of_kind("arm_fault_cleared")
        assert not s.context.events.of_kind("retry") and not s.context.events.of_kind("replan")
        tcp = kin.fk(s.cell.arm.joint_positions(), CFG.gripper.tcp_offset_mm)
        assert tcp[2, 3] >= CFG.robot.poses.safe_height_mm - 5.0
        assert abs(s.cell.gripper.state().width_mm - width) < 2.0     # no gripper anomaly: it stays as it was
    finally:
        s.close()

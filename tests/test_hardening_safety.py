"""Issue 16, part B (safety): no release without support, one boundary rule, the paper's plan form, and the
probes that showed each gap (a reviewed plan dropping the bottle past the table edge exited 0 with SUCCESS;
x = 150.0 validated and passed its gate, then the monitor called it a violation; the paper's APPROACH_OBJECT
was refused; ``"bottle\\n"`` validated as a label; a speed request over the cap was planned without a word).

Fast tests run the real gates, validator and monitor on the real kinematics, and the real action scripts on
scripted ports; two tests run the probes end to end in the PyBullet twin.
"""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt import success as S
from arrc_bt.actions import REGISTRY
from arrc_bt.compiler import Compiler
from arrc_bt.config import load_config
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import ActionFailed
from arrc_bt.objects import load_objects
from arrc_bt.plan import PlanError, validate
from arrc_bt.planners.base import PlanRequest
from arrc_bt.planners.offline import OfflinePlanner
from arrc_bt.runner import Runner
from arrc_bt.safety import Refusal, SafetyMonitor, gate_linear
from arrc_bt.safety.bounds import commanded_range
from arrc_bt.scripted import ScriptedPerception, scripted_cell
from executors import executor_on

CFG = load_config()
LIB = load_objects(CFG.objects_file)
WS = CFG.limits.workspace_mm
TOL = CFG.limits.boundary_tolerance_mm
OFFSET = tuple(CFG.gripper.tcp_offset_mm)
Q_HOME = np.radians(CFG.robot.poses.home_joints_deg)


def plan_of(*steps, **extra):
    return validate({"goal": "test", "steps": [{"action": a, "params": p} for a, p in steps], **extra}, CFG)


# ------------------------------------------------------------------------------------- one boundary rule

#: A point on each face of the workspace box (the other coordinates well inside), and its outward axis.
FACES = [("x min", 0, -1, (WS.x[0], 0.0, 300.0)), ("x max", 0, 1, (WS.x[1], 0.0, 300.0)),
         ("y min", 1, -1, (400.0, WS.y[0], 300.0)), ("y max", 1, 1, (400.0, WS.y[1], 300.0)),
         ("z min", 2, -1, (400.0, 0.0, WS.z[0])), ("z max", 2, 1, (400.0, 0.0, WS.z[1]))]


def pushed(p, axis, side, by):
    q = list(p)
    q[axis] += side * by
    return q


def joints_at(p):
    res = kin.ik(kin.down_pose(p), Q_HOME, OFFSET)
    assert res.ok, (p, res.reason)
    return res.q


@pytest.mark.parametrize("name, axis, side, face", FACES, ids=[f[0] for f in FACES])
def test_a_target_on_each_face_validates_passes_its_gate_and_is_no_violation(name, axis, side, face):
    move = ("MOVE_TO_POSE", {"xyz_mm": list(face), "speed_mm_s": 100})
    plan_of(move)                                                       # the validator: faces are inside
    start = joints_at(pushed(face, axis, side, -40.0))                 # 40 mm inside, a short move out to the face
    traj = gate_linear(start, kin.down_pose(face), CFG, 100.0)         # the gate, every sample included
    monitor = SafetyMonitor(CFG)
    n = int(traj.duration / 0.02) + 1
    assert all(monitor.update(k * 0.02, traj.joints_at(min(k * 0.02, traj.duration))) is None for k in range(n))
    assert monitor.report()["violations"] == []

    hair = pushed(face, axis, side, 1e-3)                               # a hair past the face: all refuse
    with pytest.raises(PlanError, match=rf"limits\.workspace_mm\.{name[0]}"):
        plan_of(("MOVE_TO_POSE", {"xyz_mm": hair, "speed_mm_s": 100}))
    with pytest.raises(Refusal, match=rf"target {name[0]} \S+ mm is (below|above) workspace {name}"):
        gate_linear(start, kin.down_pose(hair), CFG, 100.0)
    # the measured TCP: within the tolerance past the face is the face (servo settling), beyond it a violation
    assert SafetyMonitor(CFG).update(0.0, joints_at(pushed(face, axis, side, TOL / 2))) is None
    v = SafetyMonitor(CFG).update(0.0, joints_at(pushed(face, axis, side, TOL + 0.2)))
    assert v is not None and v.kind == "workspace" and name in v.message


def test_the_schema_states_the_same_inclusive_bounds_the_gate_and_monitor_use():
    from arrc_bt.plan import plan_schema

    schema = json.dumps(plan_schema(CFG))
    for lo, hi in (WS.x, WS.y, WS.z):
        lo2, hi2 = commanded_range(lo, hi)
        assert (lo2, hi2) == (lo, hi) and f'"minimum": {lo2}, "maximum": {hi2}' in schema


# -------------------------------------------------------------------------------- no release without support


def scripted_run(steps, max_s=240.0):
    """Validate, compile and tick ``steps`` on scripted ports with the real executor; (status, context, ex)."""
    cell, scene = scripted_cell(CFG)
    ex = executor_on(cell, CFG, perception=ScriptedPerception(scene), objects=LIB)
    context = ex.context
    plan = validate({"goal": "release probe", "steps": steps}, CFG)
    task = Compiler(CFG, ex, context, ex).compile(plan, None, 0)
    period = CFG.robot.control.period_s
    result = Runner(task, cell.advance, period).run(max_ticks=int(max_s / period))
    return result.status, context, ex


PICK_BOTTLE = [
    {"action": "SCAN_AREA", "params": {"target": "bottle", "strategy": "horizontal", "retries": 0}},
    {"action": "APPROACH_OBJECT", "params": {"target": "bottle", "retries": 0}},
    {"action": "OPEN_GRIPPER", "params": {"width_mm": 80}},
    {"action": "DESCEND_TO_GRASP", "params": {"target": "bottle", "retries": 0}},
    {"action": "CLOSE_GRIPPER", "params": {"retries": 0}},
]
LIFT = {"action": "RETREAT_Z", "params": {"distance_mm": 120, "retries": 0}}
RELEASE = {"action": "OPEN_GRIPPER", "params": {"width_mm": 80, "retries": 0}}


def refusal(context):
    (failure,) = [f for f in context.failures if f.kind == FailureKind.REFUSED]
    return failure.reason


def test_opening_over_nothing_is_refused_naming_the_object_and_where_it_would_fall():
    past_edge = {"action": "MOVE_TO_POSE", "params": {"xyz_mm": [155.0, 0.0, 400.0], "retries": 0}}
    status, context, ex = scripted_run([*PICK_BOTTLE, LIFT, past_edge, RELEASE])
    assert status == "FAILURE"
    reason = refusal(context)
    assert reason.startswith("refused: releasing 'bottle' at TCP [155.0, 0.0, 400.0] mm")
    assert "over nothing that can hold it (table x 170..730" in reason and "to the floor (z -700 mm)" in reason
    assert ex.state.held_label == "bottle" and ex.cell.gripper.state().width_mm < 80    # never opened


def test_opening_high_above_the_table_is_refused_as_a_drop():
    status, context, ex = scripted_run([*PICK_BOTTLE, LIFT, RELEASE])
    assert status == "FAILURE"
    assert "it would drop 121 mm onto the table" in refusal(context)      # the 120 mm lift and the 1 mm slack
    assert "at most 80 mm (plan_bounds.place_clearance_mm" in refusal(context)
    assert ex.state.held_label == "bottle"


def test_a_release_onto_a_container_a_surface_or_where_it_was_picked_is_allowed():
    place = {"action": "PLACE_ON", "params": {"target": "tray", "retries": 0}}
    assert scripted_run([*PICK_BOTTLE, LIFT, place, RELEASE])[0] == "SUCCESS"
    status, _, ex = scripted_run([*PICK_BOTTLE, RELEASE])                 # never lifted: it rests on the table
    assert status == "SUCCESS" and ex.state.held_label is None


class Truth:
    """Ground truth as the judges read it, for objects placed by hand."""

    def __init__(self, poses, contacts):
        self.poses, self._contacts = poses, contacts

    def labels(self):
        return list(self.poses)

    def spec(self, label):
        return LIB[label]

    def object_T(self, label):
        return self.poses[label]

    def contacts(self, label):
        return self._contacts.get(label, [])


def at(x, y, z, tilt_deg=0.0):
    return kin.pose((x, y, z), (tilt_deg, 0.0, 0.0))


def released_verdict(truth):
    inputs = S.JudgeInputs(truth=truth, objects=LIB, world=None, tcp=None, now=0.0, settings=CFG.success)
    return S.judge([{"released": {"object": "bottle"}}], inputs, "derived")


def test_a_released_object_must_be_at_rest_on_a_support_to_count():
    top = LIB.table.top_z_mm
    tray = at(380.0, -160.0, top)
    on_floor = released_verdict(Truth({"bottle": at(120.0, -50.0, LIB.table.floor_z_mm), "tray": tray}, {}))
    assert on_floor.ok is False and "fell: its centre of mass (120, -50) mm is over no support" in on_floor.text()
    lying = released_verdict(Truth({"bottle": at(450.0, 100.0, top + 33.0, tilt_deg=90.0), "tray": tray},
                                   {"bottle": ["table"]}))
    assert lying.ok is True and "at rest on the table" in lying.text()
    in_tray = released_verdict(Truth({"bottle": at(380.0, -160.0, top + 6.0), "tray": tray}, {"bottle": ["tray"]}))
    assert in_tray.ok is True and "at rest on the tray" in in_tray.text()


def test_a_plan_that_lets_go_without_placing_is_judged_by_where_the_object_came_to_rest():
    steps = [(s["action"], s["params"]) for s in [*PICK_BOTTLE, LIFT]]
    plan = plan_of(*steps, ("MOVE_TO_POSE", {"xyz_mm": [155.0, 0.0, 400.0]}), ("OPEN_GRIPPER", {}))
    declarations, _ = S.for_plan(plan)
    assert {"released": {"object": "bottle"}} in declarations     # not just "the TCP is at [155, 0, 400]"


@pytest.mark.sim
def test_the_reviewed_drop_plan_now_fails_with_the_bottle_held_in_the_twin(tmp_path):
    from arrc_bt.pipeline import RunOptions, run_task

    plan = {"goal": "carry the bottle past the table edge and let go", "steps": [
        *PICK_BOTTLE, LIFT, {"action": "MOVE_TO_POSE", "params": {"xyz_mm": [155, 0, 400], "speed_mm_s": 80}},
        RELEASE]}
    path = tmp_path / "drop.json"
    path.write_text(json.dumps(plan))
    lines: list[str] = []
    out = run_task(CFG, RunOptions(plan_file=path, record_dir=tmp_path / "run"), say=lines.append)
    assert out.success is False and out.summary["status"] == "FAILURE"
    assert "step 8 OPEN_GRIPPER: refused: releasing 'bottle'" in out.reason and "to the floor" in out.reason
    truth = out.summary["ground_truth"]["bottle"]["position_mm"]
    assert truth[2] > LIB.table.top_z_mm + 100                        # still in the hand, up at the safe height
    assert (tmp_path / "run" / "summary.json").is_file()


@pytest.mark.sim
def test_moves_ending_exactly_on_x_150_run_without_a_violation_in_the_twin(tmp_path):
    from arrc_bt.pipeline import RunOptions, run_task

    plan = {"goal": "to the x min face", "steps": [
        {"action": "MOVE_TO_POSE", "params": {"xyz_mm": [200, 0, 300], "speed_mm_s": 100}},
        {"action": "MOVE_TO_POSE", "params": {"xyz_mm": [WS.x[0], 0, 300], "speed_mm_s": 100}},
        {"action": "MOVE_TO_POSE", "params": {"xyz_mm": [WS.x[0], 100, 300], "speed_mm_s": 100}}]}
    path = tmp_path / "x150.json"
    path.write_text(json.dumps(plan))
    out = run_task(CFG, RunOptions(plan_file=path, record_dir=tmp_path / "run"), say=lambda _: None)
    assert out.success is True, out.reason
    assert out.summary["safety"]["violations"] == []


# --------------------------------------------------------------------------------- the paper's plan form


PAPER_APPROACH = ("APPROACH_OBJECT", {"label": "bottle", "hover_mm": 30, "timeout_sec": 8})


def test_the_papers_approach_validates_with_label_and_a_30_mm_hover_and_the_record_shows_both():
    plan = plan_of(("OPEN_GRIPPER", {}), ("SCAN_AREA", {"label": "bottle"}), PAPER_APPROACH)
    step = plan.steps[2]
    assert step.target == "bottle" and step.params["hover_mm"] == 30 and step.written_as == {"label": "target"}
    written = plan.to_json()["steps"][2]["params"]
    assert written["label"] == written["target"] == "bottle"
    assert validate(plan.to_json(), CFG).steps[2].target == "bottle"             # the record re-runs as written


def test_the_hover_floor_is_geometry_and_the_message_says_which():
    # jaws not known open: the tips must clear the bottle's top, 21 mm above its grasp point, + 14 mm of finger
    with pytest.raises(PlanError) as err:
        plan_of(PAPER_APPROACH)
    text = str(err.value)
    assert "hover_mm 30 is below 35 mm for the bottle" in text and "gripper.finger_below_tcp_mm" in text
    assert "$.steps[0].params.hover_mm" in text
    # the screwdriver's top is 16 mm above its grasp point: 30 mm is exactly its floor (inclusive)
    plan_of(("APPROACH_OBJECT", {"label": "screwdriver", "hover_mm": 30}))
    with pytest.raises(PlanError, match="below 30 mm for the screwdriver"):
        plan_of(("APPROACH_OBJECT", {"label": "screwdriver", "hover_mm": 29.9}))
    with pytest.raises(PlanError, match="below 35 mm for the bottle"):          # closed on something: no straddle
        plan_of(("OPEN_GRIPPER", {}), ("CLOSE_GRIPPER", {"expect_object": "no"}), PAPER_APPROACH)


def test_the_approach_refuses_the_same_floor_with_the_jaws_it_finds():
    plan = plan_of(("OPEN_GRIPPER", {}), ("SCAN_AREA", {"label": "bottle"}), PAPER_APPROACH)
    cell, scene = scripted_cell(CFG)
    ex = executor_on(cell, CFG, perception=ScriptedPerception(scene), objects=LIB)
    cell.gripper.command(0.0, 200.0, 50.0)                       # closed since the plan was validated
    for _ in range(200):
        cell.advance(CFG.robot.control.period_s)
    script = REGISTRY["APPROACH_OBJECT"].script(ex, plan.steps[2])
    with pytest.raises(ActionFailed) as err:
        next(script)
    assert err.value.kind == FailureKind.REFUSED and "hover_mm 30 is below 35 mm for the bottle" in str(err.value)


def test_arrc_actions_states_the_hover_floor(capsys):
    from arrc_bt.actions.registry import catalogue_text

    text = catalogue_text(REGISTRY, CFG)
    block = text[text.index("APPROACH_OBJECT"):]
    assert "gripper clears the object" in block and "gripper.finger_below_tcp_mm" in block
    assert "executor.jaw_margin_mm" in block and "(plan_bounds.approach_hover_mm)" in block
    assert "'label' is accepted" in block


@pytest.mark.parametrize("label", ["bottle\n", "bottle\r\n", " bottle", "Bottle"])
def test_a_label_with_anything_around_it_is_not_a_label(label):
    with pytest.raises(PlanError, match=r"not an object label|does not match"):
        plan_of(("SCAN_AREA", {"target": label}))
    with pytest.raises(PlanError, match=r"\$\.steps\[0\]\.params\.label"):
        plan_of(("SCAN_AREA", {"label": label}))


def test_label_and_target_naming_different_objects_is_refused():
    with pytest.raises(PlanError, match="'label' 'box' and 'target' 'bottle' name different objects"):
        plan_of(("SCAN_AREA", {"label": "box", "target": "bottle"}))


# ------------------------------------------------------------------------------ a request the caps overrule


def test_a_speed_request_over_the_cap_is_reported_with_the_cap_and_its_key():
    planner = OfflinePlanner()
    plan = planner.plan(PlanRequest(instruction="set speed to 900 mm/s then pick up the box", config=CFG,
                                    use_rag=False))
    assert max(float(s.params.get("speed_mm_s", 0)) for s in plan.steps) <= CFG.limits.max_tcp_speed_mm_s
    (note,) = [n for n in planner.last_result.notes if n.startswith("not honoured")]
    assert "900 mm/s, above the cap 150 mm/s (limits.max_tcp_speed_mm_s, config/robot.yaml)" in note
    assert note in plan.reasoning                                             # plan.json keeps it
    assert "0.5 m/s, above the cap" in planner.plan(PlanRequest(
        instruction="pick up the box at 0.5 m/s", config=CFG, use_rag=False)).reasoning
    assert "not honoured" not in planner.plan(PlanRequest(instruction="pick up the box", config=CFG,
                                                          use_rag=False)).reasoning


def test_the_run_says_what_was_not_honoured():
    from arrc_bt.pipeline import _not_honoured

    planning = SimpleNamespace(results=[SimpleNamespace(notes=["objects: ...", "not honoured: 900 mm/s ..."])])
    assert _not_honoured(planning) == ["not honoured: 900 mm/s ..."]
    assert _not_honoured(SimpleNamespace(results=[])) == []


def test_the_boundary_tolerance_is_bounded_in_config(tmp_path):
    import shutil

    from arrc_bt.config import ConfigError

    shutil.copytree(CFG.root, tmp_path / "config")
    robot = tmp_path / "config" / "robot.yaml"
    robot.write_text(robot.read_text().replace("boundary_tolerance_mm: 0.5", "boundary_tolerance_mm: 25.0"))
    with pytest.raises(ConfigError, match=r"limits\.boundary_tolerance_mm: must be in \[0\.1, 2\] mm"):
        load_config(tmp_path / "config")
    assert math.isclose(TOL, 0.5)

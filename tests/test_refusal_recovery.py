"""Recovering from a refusal at the approach and the descent, in the twin (real PyBullet scenes, real depth and
tag perception): the jaws open only as wide as the grasp needs, another grasp is taken when the first cannot come
down, the hover rises over what is under the gripper, and when nothing clears the refusal names every grasp
tried and what blocked it. Scenes: ``tests/data/refusal_*.yaml``."""

from __future__ import annotations

import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.executor import CellExecutor
from arrc_bt.failures import FailureKind
from arrc_bt.plan import validate
from executors import executor_on

pytestmark = pytest.mark.sim

CFG = load_config()
DATA = Path(__file__).parent / "data"

#: open fully, look, hover, descend, close and lift: the pick of every plan that picks the screwdriver
PICK = [
    {"action": "OPEN_GRIPPER", "params": {"width_mm": 85}},
    {"action": "APPROACH_OBJECT", "params": {"target": "screwdriver", "hover_mm": 100}},
    {"action": "DESCEND_TO_GRASP", "params": {"target": "screwdriver"}},
    {"action": "CLOSE_GRIPPER", "params": {}},
    {"action": "RETREAT_Z", "params": {"distance_mm": 80}},
]


@pytest.fixture(scope="module")
def config_root(tmp_path_factory: Any) -> Path:
    root = tmp_path_factory.mktemp("cfg") / "config"
    shutil.copytree(CFG.root, root)
    for scene in DATA.glob("refusal_*.yaml"):
        shutil.copy(scene, root / "scenes" / scene.name)
    return root


def _cell_looking(config_root: Path, scene: str) -> Any:
    """The twin with ``scene``, the arm put (set-up, not a move) at a top-down view over the screwdriver, one look
    taken: the world model and the height map know the scene, as after a scan."""
    from arrc_bt.backends import make_cell

    cfg = load_config(config_root)
    cell = make_cell(cfg, scene=scene)
    ex = executor_on(cell, cfg)
    T = cell.ground_truth.object_T("screwdriver")
    res = kin.ik(kin.down_pose((T[0, 3], T[1, 3], 420.0), 0.0), ex.q(), ex.offset)
    assert res.ok, res.reason
    cell.handles.robot.reset_joints(res.q)
    for _ in ex.observe():
        cell.advance(ex.period)
    assert ex.fresh("screwdriver") is not None
    return cell, ex, cfg


def _run_pick(cell: Any, ex: CellExecutor, cfg: Any, steps: list[dict[str, Any]]) -> tuple[str, list[str]]:
    """Run the plan; the status, and every label the robot touched other than the screwdriver."""
    from arrc_bt.compiler import Compiler
    from arrc_bt.runner import Runner

    plan = validate({"goal": "pick the screwdriver", "steps": steps}, cfg)
    task = Compiler(cfg, ex, ex.context, ex).compile(plan, None, 0)
    touched: set[str] = set()
    others = [label for label in cell.ground_truth.labels() if label != "screwdriver"]

    def advance(dt: float) -> None:
        cell.advance(dt)
        touched.update(label for label in others if "robot" in cell.ground_truth.contacts(label))

    result = Runner(task, advance, ex.period).run(max_ticks=int(60.0 / ex.period))
    return result.status, sorted(touched)


def test_a_descent_whose_open_finger_lands_on_a_neighbour_goes_down_with_the_jaws_just_wide_enough(config_root):
    """The marker lies along the handle, 45 mm from its axis: with the jaws at the plan's 85 mm, wherever along
    the handle it grasps, a finger comes down on it (the old behaviour: the descent refused). The approach closes
    them to the handle's pre-grasp opening (its width, the uncertainty and clearance each side, plus
    executor.jaw_margin_mm), the descent clears the marker, and the screwdriver is lifted by friction, the marker
    never touched."""
    cell, ex, cfg = _cell_looking(config_root, "refusal_marker")
    with cell:
        status, touched = _run_pick(cell, ex, cfg, PICK)
        narrow = ex.context.events.of_kind("narrow")
        assert narrow and narrow[0]["from_mm"] == pytest.approx(85.0, abs=0.5)
        assert 36.0 + 2 * 4.0 < narrow[0]["to_mm"] < 70.0, narrow[0]
        assert status == "SUCCESS", [f.reason for f in ex.context.failures]
        assert touched == []
        assert cell.ground_truth.held("screwdriver")
        assert cell.ground_truth.object_T("screwdriver")[2, 3] > ex.floor_z_mm + 50.0


def test_the_fixed_hover_over_a_can_rises_clear_and_the_pick_goes_round_the_can(config_root):
    """Cluttered seed 29's layout. With the jaws fully open, the 100 mm hover over the hint grasp puts a finger into
    the can: :func:`hover_clearing` raises it until the tool's lowest point is recovery.hover_clearance_mm above
    the can's top, and the raised pose touches nothing. The pick itself (the old code refused its hover) goes down
    with the jaws just wide enough on a grasp whose descent clears the can, and lifts the screwdriver."""
    from arrc_bt.actions.approach_object import hover_clearing
    from arrc_bt.manipulation import manipulation
    from arrc_bt.safety.collision import tool_contact

    cell, ex, cfg = _cell_looking(config_root, "refusal_can")
    with cell:
        ex.cell.gripper.command(85.0, 200, 50)
        for _ in range(30):
            cell.advance(ex.period)
        T_obj = ex.object_pose("screwdriver", ex.require("screwdriver"))
        world = ex.obstacles(contact={"screwdriver"})
        hint = T_obj @ ex.spec("screwdriver").grasp_in_object()
        hits = []
        for goal in (hint, hint @ kin.pose((0.0, 0.0, 0.0), (0.0, 0.0, 180.0))):     # its two yaws
            fixed = goal.copy()
            fixed[2, 3] += 100.0
            hits.append((tool_contact(fixed[None], ex.tool(), world), goal))
        hit, goal = next((h, g) for h, g in hits if h is not None)
        assert "can" in hit.obstacle and "finger" in hit.part
        raised = hover_clearing(ex, "screwdriver", goal, 100.0)
        can_top = ex.floor_z_mm + ex.objects["can"].height_mm()
        clearance = manipulation(cfg).recovery.hover_clearance_mm
        tips = goal[2, 3] + raised - cfg.gripper.finger_below_tcp_mm
        assert tips >= can_top + clearance - 4.0                       # the map's top is within a cell's noise
        up = goal.copy()
        up[2, 3] += raised
        assert tool_contact(up[None], ex.tool(), world) is None
        assert ex.context.events.of_kind("hover_raised")[0]["blocked_by"] == hit.obstacle

        status, touched = _run_pick(cell, ex, cfg, PICK)
        assert status == "SUCCESS", [f.reason for f in ex.context.failures]
        assert touched == [] and cell.ground_truth.held("screwdriver")


def test_when_no_grasp_clears_the_refusal_names_every_grasp_tried_and_what_blocked_it(config_root):
    """The handle between the block and the bottle: every grasp along it, at both pad heights and both yaws, would
    bring the gripper body down onto one of them. The approach is refused before anything moves, and the refusal
    names, grouped, every grasp tried and what blocked it, both neighbours by name."""
    cell, ex, cfg = _cell_looking(config_root, "refusal_boxed_in")
    with cell:
        q0 = ex.q()
        status, touched = _run_pick(cell, ex, cfg, PICK[:3])
        assert status == "FAILURE"
        failure = ex.context.failures[0]
        assert failure.kind == FailureKind.REFUSED and failure.action == "APPROACH_OBJECT", failure
        reason = failure.reason
        assert reason.startswith("approach to 'screwdriver' refused before moving: no grasp can be made"), reason
        assert "would meet the block" in reason and "would meet the bottle" in reason, reason
        assert "mm along the object, pads 20/" in reason and "36 mm up" in reason, reason
        tried = sum(int(n) for n in re.findall(r"(\d+) grasps? \(at x", reason))
        assert tried >= 20, reason                  # 15 grasps from the screwdriver's shape, each at two yaws
        assert touched == []
        assert np.max(np.abs(ex.q() - q0)) < np.radians(0.5)          # refused before anything moved

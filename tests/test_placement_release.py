"""The release opens just wide enough: the held width plus ``placement.release_margin_mm`` a side, so the open
fingers take no more of a container than they must and a second object fits beside the first."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from arrc_bt import grasping
from arrc_bt.actions.open_gripper import release_width
from arrc_bt.config import load_config
from arrc_bt.objects import load_objects
from arrc_bt.placement import release_opening_mm
from arrc_bt.plan import PlanError, validate
from arrc_bt.planners.base import PlanRequest
from arrc_bt.planners.everything import select
from arrc_bt.planners.offline import OfflinePlanner
from arrc_bt.state import Held

CFG = load_config()


def _config_with_margin(tmp_path: Path, margin_mm: float):
    """The shipped config folder with another release margin in manipulation.yaml."""
    root = tmp_path / f"config_{margin_mm:g}"
    shutil.copytree(Path(CFG.root), root)
    path = root / "manipulation.yaml"
    data = yaml.safe_load(path.read_text())
    data["placement"]["release_margin_mm"] = margin_mm
    path.write_text(yaml.safe_dump(data))
    return load_config(root)


def _release_steps(cfg, text: str) -> list[float]:
    plan = OfflinePlanner().plan(PlanRequest(text, cfg, (), (), use_rag=False))
    widths = [s.params["width_mm"] for s in plan.steps if s.action == "OPEN_GRIPPER"]
    assert plan.steps[0].action == "OPEN_GRIPPER" and widths[0] == cfg.gripper.stroke_mm[1]   # the pre-open: full
    return widths[1:]


def test_a_second_object_fits_beside_the_first_only_with_the_narrower_release(tmp_path):
    """The screwdriver along one side of the 170 mm-wide tray, then the 66 mm bottle beside it: with the jaws
    opened just wide enough at the screwdriver's release there is room; opened to the full stroke (a margin
    that wide), the fingers keep the screwdriver near the middle and the bottle does not fit."""
    chosen, left = select(["screwdriver", "bottle"], "tray", [], CFG)
    assert chosen == ["screwdriver", "bottle"] and left == []
    wide = _config_with_margin(tmp_path, 30.0)
    assert release_opening_mm(load_objects(wide.objects_file).objects["screwdriver"],
                              grasping.best(load_objects(wide.objects_file).objects["screwdriver"], wide).in_object,
                              wide) == wide.gripper.stroke_mm[1]
    chosen, left = select(["screwdriver", "bottle"], "tray", [], wide)
    assert chosen == ["screwdriver"] and len(left) == 1 and left[0].startswith("bottle: no free space")


def test_the_planned_release_width_is_the_held_width_plus_the_configured_margin(tmp_path):
    """The offline plan's release after each PLACE_ON: the object's width at its grasp plus the margin on each
    side, read from manipulation.yaml (another margin, another width); never the 85 mm of the pre-open."""
    text = "put the screwdriver and the bottle on the tray"
    lib = load_objects(CFG.objects_file).objects
    configs = {m: _config_with_margin(tmp_path, m) for m in (4.0, 9.0)}
    widths = {m: _release_steps(cfg, text) for m, cfg in configs.items()}
    for label, w4, w9 in zip(("screwdriver", "bottle"), widths[4.0], widths[9.0]):
        g = grasping.best(lib[label], CFG)
        assert g.width_mm + 8.0 <= w4 < 60.0                      # at least the held width plus 4 mm a side
        assert w9 - w4 == pytest.approx(10.0, abs=0.5)            # 5 mm more a side
        assert w4 == pytest.approx(release_opening_mm(lib[label], g.in_object, configs[4.0]), abs=0.5)


def test_a_plan_release_wider_than_the_stroke_is_refused_by_the_validator():
    doc = {"goal": "let go", "steps": [{"action": "OPEN_GRIPPER", "params": {"width_mm": 90}}]}
    with pytest.raises(PlanError, match=r"width_mm.*85"):
        validate(doc, CFG)


def test_a_release_is_never_narrower_than_what_lets_go_of_the_held_object():
    """At run time the jaws' reading counts: a plan's width below the held width plus the margins is widened
    to it (an 'opening' narrower than the object would squeeze it); a wider one is kept; none, just wide
    enough."""
    from tests.test_actions import scripted_executor

    ex, cell = scripted_executor()
    spec = ex.spec("screwdriver")
    g = grasping.best(spec, CFG)
    ex.state.held = Held("screwdriver", 10.0, np.linalg.inv(g.in_object))
    cell.gripper.width = 38.0                                 # the jaws read a little wider than the handle
    need = release_width(ex, None)
    assert need == pytest.approx(38.0 + 2 * 4.0, abs=0.05)
    assert release_width(ex, 20.0) == pytest.approx(need) and release_width(ex, 80.0) == 80.0


def test_a_scan_after_a_narrow_release_opens_the_jaws_and_counts_only_its_own_views():
    """After a release just wide enough the jaws stand at 44 mm; the next search opens them to the stroke before
    it looks (the fingers hang in the camera's image), and judges the table's coverage by its own looks, not by
    an earlier search's map (whose views the arm no longer has)."""
    from arrc_bt.actions.scan_area import coverage
    from arrc_bt.plan import Step
    from tests.test_actions import drive, scripted_executor

    ex, cell = scripted_executor()
    earlier = coverage(ex, ["box"])
    earlier.seen[:] = True                                    # an earlier search's map: everything covered
    cell.gripper.width = 44.0
    drive(ex, "SCAN_HORIZONTAL", Step(0, "SCAN_AREA", {"target": "box", "strategy": "horizontal",
                                                       "speed_mm_s": 100.0}))
    assert cell.gripper.state().width_mm == CFG.gripper.stroke_mm[1]
    assert ex.coverage is not earlier and ex.coverage.views >= 1 and ex.coverage.fraction < 1.0


@pytest.mark.parametrize("stuck", [False, True])
def test_a_release_whose_jaws_stay_shut_is_a_failure_with_the_object_still_held(monkeypatch, stuck):
    """Jaws that stop short of the opening while letting go (a finger wedged against the object) are tried once
    at the full stroke; still short, OPEN_GRIPPER fails naming the object and the executor still counts it as
    held: the retreat would otherwise carry it off and drop it on the way home. (The release gate, which judges
    where the object would come to rest, is not what is tested here.)"""
    from arrc_bt.actions import open_gripper
    from arrc_bt.lifecycle import Progress
    from arrc_bt.plan import Step
    from tests.test_actions import drive, scripted_executor

    monkeypatch.setattr(open_gripper, "check_release", lambda ex: None)
    ex, cell = scripted_executor()
    spec = ex.spec("screwdriver")
    g = grasping.best(spec, CFG)
    ex.state.held = Held("screwdriver", 10.0, np.linalg.inv(g.in_object))
    cell.gripper.width, cell.gripper.load = 36.0, 45.0
    commands = []
    real = cell.gripper.command
    cell.gripper.command = lambda w, s, f: commands.append(w) if stuck else real(w, s, f)
    progress, action = drive(ex, "OPEN_GRIPPER", Step(0, "OPEN_GRIPPER", {"width_mm": 46.0, "speed_sdk": 200.0}))
    if not stuck:
        assert progress == Progress.SUCCESS and ex.state.held is None
        return
    assert progress == Progress.FAILURE and commands == [46.0, CFG.gripper.max_width_mm]
    assert ex.state.held is not None and ex.state.held.label == "screwdriver"
    assert "'screwdriver' not released" in action.reason and "still in the hand" in action.reason

"""RETREAT_Z's draw-out from under an overhang needs no space a look has not seen: the held object slides along
its own length through the volume it filled itself, only just clear of the table, and rises once out.

The plain twin's occluded-screwdriver case, its arc scan made to find the tag from the RIGHT view (the side of
the shelf's back wall, as the emulated cell's shipped sweep does): no look sees the space under the plate
beside the handle, and the height map keeps it solid. Lifting first, into that space, was refused. The LEFT
view (the open side) is the shipped plain run (tests/test_run_sim.py).
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from arrc_bt.actions.retreat_z import vacated
from arrc_bt.config import load_config
from arrc_bt.height_map import HeightMap
from arrc_bt.manipulation import manipulation
from arrc_bt.objects import load_objects
from arrc_bt.pipeline import RunOptions, Session
from arrc_bt.plan import validate
from arrc_bt.safety.collision import Obstacles

ROOT = Path(__file__).resolve().parent.parent
CFG = load_config()


def config_right(tmp_path: Path):
    """The shipped config with the LEFT arc view's J1 0.1 deg further round: from CENTER, RIGHT is then the
    nearer side view, and the arc scan looks from it first (the views are otherwise equally far)."""
    folder = tmp_path / "config"
    shutil.copytree(ROOT / "config", folder)
    path, old = folder / "robot.yaml", "    LEFT: [62.0, "
    text = path.read_text(encoding="utf-8")
    assert old in text
    path.write_text(text.replace(old, "    LEFT: [62.1, "), encoding="utf-8")
    return load_config(folder)


@pytest.mark.sim
def test_the_screwdriver_found_from_the_shelfs_back_is_drawn_out_then_lifted(tmp_path):
    config = config_right(tmp_path)
    steps = json.loads((ROOT / "examples" / "plans" / "screwdriver_to_tray.json").read_text())["steps"][:6]
    steps[0]["params"].update(strategy="arc", retries=0)
    s = Session.open(config, RunOptions(scene="occluded_screwdriver", record_dir=tmp_path / "run"))
    try:
        truth = s.cell.ground_truth
        before = truth.object_pose("screwdriver")[0]
        task = s.compile(validate({"goal": "pick the screwdriver from under the shelf", "steps": steps}, config))
        result = s.runner(task).run(max_ticks=s.max_ticks())
        views = [e["what"] for e in s.context.events.of_kind("move") if e["what"].startswith("arc view")]
        assert views[-1] == "arc view RIGHT" and "arc view LEFT" not in views      # found from the back side
        assert result.status == "SUCCESS", s.context.events.of_kind("failure")
        (extract,) = s.context.events.of_kind("extract")
        out = np.asarray(extract["direction"])
        after = truth.object_pose("screwdriver")[0]
        assert truth.held("screwdriver") and truth.tilt_deg("screwdriver") < 10.0  # in the hand, level
        assert float((after - before)[:2] @ out) > 0.9 * CFG.robot.executor.overhang_extract_mm   # drawn out
        assert after[2] - before[2] > 90.0                                           # then lifted
    finally:
        s.close()


@pytest.mark.sim
def test_a_screwdriver_whose_shaft_lies_under_a_shelf_is_drawn_out_before_the_rise(tmp_path):
    """Shelf family, seed 7: the tag (on the handle) is seen from above, so the approach notes no overhang, but the
    shaft lies under the plate where no look saw: the straight rise is refused. RETREAT_Z draws the screwdriver
    out along its length, the way the rise then clears, and rises."""
    steps = [{"action": a, "params": p} for a, p in (
        ("SCAN_AREA", {"target": "screwdriver", "strategy": "horizontal", "retries": 0}),
        ("APPROACH_OBJECT", {"target": "screwdriver", "hover_mm": 100, "speed_mm_s": 80}),
        ("OPEN_GRIPPER", {"width_mm": 85}),
        ("DESCEND_TO_GRASP", {"target": "screwdriver", "speed_mm_s": 20}),
        ("CLOSE_GRIPPER", {"force_sdk": 45, "speed_sdk": 100}),
        ("RETREAT_Z", {"distance_mm": 120, "speed_mm_s": 40}))]
    s = Session.open(CFG, RunOptions(scene="family_shelf_clutter", seed=7, record_dir=tmp_path / "run"))
    try:
        truth = s.cell.ground_truth
        before = truth.object_pose("screwdriver")[0]
        task = s.compile(validate({"goal": "pick the screwdriver from beside the shelf", "steps": steps}, CFG))
        result = s.runner(task).run(max_ticks=s.max_ticks())
        assert not s.context.events.of_kind("approach_unconfirmed")                  # the tag was seen from above
        assert result.status == "SUCCESS", s.context.events.of_kind("failure")
        (extract,) = s.context.events.of_kind("extract")
        assert extract["reason"].startswith("the straight rise was refused")
        after = truth.object_pose("screwdriver")[0]
        assert truth.held("screwdriver") and truth.tilt_deg("screwdriver") < 10.0
        drawn = float((after - before)[:2] @ np.asarray(extract["direction"]))
        assert drawn > 0.9 * CFG.robot.executor.overhang_extract_mm and after[2] - before[2] > 100.0
    finally:
        s.close()


def _world(config, pose: np.ndarray, top: np.ndarray):
    """A map whose every cell is known with ``top`` (no gap seen: solid to the table) and the screwdriver's
    former place, as the executor builds the world while it is held."""
    objects = load_objects(config.root / "objects.yaml")
    t = objects.table
    hm = HeightMap.for_table(config, t.center_xy_mm, t.size_mm[:2], t.top_z_mm)
    hm.top[:], hm.known[:] = top, True
    world = Obstacles(float(t.top_z_mm), ((0.0, -1e3), (1e3, 1e3)), manipulation(config).collision, height_map=hm)
    world.add_object("screwdriver", objects["screwdriver"], pose, solid=False)
    ex = SimpleNamespace(obstacles=lambda: world, objects=objects, spec=lambda label: objects[label],
                         state=SimpleNamespace(target=lambda label: SimpleNamespace(pose=pose)))
    return ex, hm, objects


@pytest.mark.parametrize("xy, yaw", [((416.7, 116.2), 125.0), ((500.0, -150.0), -40.0), ((300.0, 0.0), 0.0)])
def test_only_the_held_objects_own_former_volume_is_freed(xy, yaw):
    """Under a plate no look saw into (every cell solid to 196 mm), the screwdriver's own footprint becomes free
    up to its top plus the map's band; beside it, and above that, the map stays as it was."""
    table_z = 40.0
    pose = np.eye(4)
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[:3, 3] = (*xy, table_z)
    ex, hm, _ = _world(CFG, pose, table_z + 156.0)
    world = vacated(ex, "screwdriver")
    lower, under, upper = world.obstacle_layers()
    band, half = hm.settings.table_band_mm, hm.cell_mm / 2
    gx, gy = hm.cell_centres()
    d = np.stack([gx - xy[0], gy - xy[1]], axis=-1)
    along, across = d @ np.array([c, s]), d @ np.array([-s, c])
    handle = (np.abs(along + 35.0) <= 75.0 - half) & (np.abs(across) <= 18.0 - half)    # inside the handle
    assert handle.sum() > 50
    assert np.all(np.isnan(lower[handle])) and np.allclose(under[handle], table_z + 40.0 + band)
    assert np.allclose(upper[handle], table_z + 156.0)                                 # the plate stays
    beside = (np.abs(along + 35.0) <= 75.0) & (np.abs(across) > 18.0 + 2 * hm.cell_mm) & (np.abs(across) < 60.0)
    assert beside.any() and np.allclose(lower[beside], table_z + 156.0)               # solid as before
    untouched = ex.obstacles().obstacle_layers()
    assert np.allclose(untouched[0][handle], table_z + 156.0)                          # the executor's own world

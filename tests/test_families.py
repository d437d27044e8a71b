"""Scene families: data in config/scenes/ that draw the container's pose too, yaw over the full circle, clutter
density, occluders (the paper's occluded case as a rigid group at a random pose) and objects near the reach
limits; every draw on the table, clear of its neighbours and with its grasp point inside the workspace (no
physics: the layouts only)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from arrc_bt.config import load_config
from arrc_bt.scene import clearance_mm, load_layout
from executors import executor_on

CONFIG = load_config()
WS = CONFIG.robot.limits.workspace_mm
FAMILIES = ["family_tray_anywhere", "family_reach_edge", "family_shelf_clutter", "family_occluded"]
SEEDS = range(10)


@functools.cache
def _layouts(name: str):
    return tuple(load_layout(CONFIG, name, seed) for seed in SEEDS)


@pytest.mark.parametrize("name", FAMILIES)
def test_every_draw_is_on_the_table_clear_and_reachable(name):
    for layout in _layouts(name):
        objs = layout.objects
        for i, a in enumerate(objs):
            for b in objs[i + 1:]:
                assert clearance_mm(a, b) >= 0, (name, layout.seed, a.label, b.label)
            if a.spec.grasp is not None and a.spec.role != "obstacle":
                T = a.T_world_object(layout.library.table.top_z_mm) @ a.spec.grasp_in_object()
                assert WS.x[0] <= T[0, 3] <= WS.x[1] and WS.y[0] <= T[1, 3] <= WS.y[1], (name, layout.seed, a.label)


def test_the_container_moves_and_objects_turn_over_the_full_circle():
    layouts = _layouts("family_tray_anywhere")
    trays = np.array([lay["tray"].xy_mm for lay in layouts])
    assert np.ptp(trays[:, 0]) > 150 and np.ptp(trays[:, 1]) > 200           # over the table, not one place
    yaws = [lay[o].yaw_deg for lay in layouts for o in ("screwdriver", "bottle", "box", "tray")]
    quadrants = {math.floor((y % 360) / 90) for y in yaws}
    assert quadrants == {0, 1, 2, 3}
    assert len({len(lay.objects) for lay in layouts}) >= 3                   # clutter density varies


def test_the_reach_family_puts_objects_near_the_workspace_limits():
    for layout in _layouts("family_reach_edge"):
        for label in ("bottle", "box", "screwdriver"):
            x, y = layout[label].xy_mm
            assert min(WS.x[1] - x, WS.y[1] - abs(y)) <= 100, (layout.seed, label, x, y)


def test_the_shelf_family_always_has_an_occluder_and_dense_clutter():
    for layout in _layouts("family_shelf_clutter"):
        assert "shelf" in layout.labels()
        assert len(layout.objects) >= 2 + 3 + 4


@pytest.mark.parametrize("corner", [(620.0, -290.0, 120.0), (180.0, -290.0, 60.0)])
def test_go_home_from_a_far_corner_is_split_into_legs_within_the_single_move_limit(corner):
    """The eval saw GO_HOME refused as one 401-429 mm move from the family scenes' far corners: from there it is
    sent as several gated legs, each within the limit of its own start, and it ends at home."""
    from arrc_bt import kinematics as kin
    from arrc_bt.lifecycle import Progress
    from arrc_bt.plan import validate
    from arrc_bt.scripted import ScriptedPerception, scripted_cell

    cell, scene = scripted_cell(CONFIG)
    offset = CONFIG.gripper.tcp_offset_mm
    home = np.radians(CONFIG.robot.poses.home_joints_deg)
    solution = kin.ik(kin.down_pose(corner, 0.0), home, offset)
    assert solution.ok
    cell.arm.q = np.asarray(solution.q, float)
    assert np.linalg.norm(kin.fk(cell.arm.q, offset)[:3, 3] - kin.fk(home, offset)[:3, 3]) > \
        CONFIG.limits.max_single_move_mm
    ex = executor_on(cell, CONFIG, perception=ScriptedPerception(scene))
    context = ex.context
    step = validate({"goal": "home", "steps": [{"action": "GO_HOME", "params": {}}]}, CONFIG).steps[0]
    starts = []
    context.events.subscribe(lambda e: starts.append(kin.fk(ex.q(), offset)[:3, 3]) if e["event"] == "move" else None)
    action = ex("GO_HOME", step)
    action.start(ex.now())
    for _ in range(int(120.0 / ex.period)):
        progress = action.step(ex.now())
        if progress != Progress.RUNNING:
            break
        cell.advance(ex.period)
    assert progress == Progress.SUCCESS, [f.reason for f in context.failures]
    assert np.allclose(ex.q(), home, atol=math.radians(0.5))
    ends = [*starts[1:], kin.fk(ex.q(), offset)[:3, 3]]
    assert len(starts) >= 2
    assert all(np.linalg.norm(b - a) <= CONFIG.limits.max_single_move_mm for a, b in zip(starts, ends))

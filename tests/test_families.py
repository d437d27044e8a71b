"""Scene families: data in config/scenes/ that draw the container's pose too, yaw over the full circle, clutter
density, occluders and objects near the reach limits; every draw on the table, clear of its neighbours and
with its grasp point inside the workspace (no physics: the layouts only)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from arrc_bt.config import load_config
from arrc_bt.scene import clearance_mm, load_layout

CONFIG = load_config()
WS = CONFIG.robot.limits.workspace_mm
FAMILIES = ["family_tray_anywhere", "family_reach_edge", "family_shelf_clutter"]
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

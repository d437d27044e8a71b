"""A placement into the tray under the edge of something overhanging it (a shelf's plate, seen in depth): the spot
is chosen where the gripper body, the camera housing and the held object clear it all the way down, before the
move's gate has to refuse it (``family_shelf_clutter`` seed 72: "lower screwdriver onto tray refused: ... the
gripper body 12 mm into an untagged overhang 131-156 mm above the table"). Real PyBullet scene and depth, the
real height map with the plate written into it, the real collision model and gate."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from arrc_bt.actions.place_on import place_pose
from arrc_bt.config import load_config
from arrc_bt.safety.collision import tool_contact
from arrc_bt.state import Held
from executors import executor_on, look_down_at

pytestmark = pytest.mark.sim

CFG = load_config()


def test_the_screwdriver_goes_into_the_tray_where_the_gripper_body_clears_a_plate_over_its_wall():
    from arrc_bt.backends import make_cell

    cell = make_cell(CFG, scene="default")
    try:
        ex = executor_on(cell, CFG)
        look_down_at(ex, "tray", dx_mm=-40.0, dy_mm=20.0)
        T_tray = cell.ground_truth.object_T("tray")

        # A plate 125-131 mm above the table over the tray's -y wall and 45 mm of its floor: depth sees it as an
        # occupant along that side, and the free spot with the most clearance beside it puts the gripper body
        # (65 mm either side of the TCP across the jaws, its bottom 87 mm above the TCP) under the plate.
        hm = ex.world.height_map
        table = ex.objects.table.top_z_mm
        gx, gy = hm.cell_centres()
        y_wall = T_tray[1, 3] - 90.0
        plate = (np.abs(gx - T_tray[0, 3]) <= 160.0) & (gy >= y_wall - 40.0) & (gy <= y_wall + 50.0)
        hm.top[plate], hm.known[plate] = table + 131.0, True
        hm.over_lo[plate], hm.base_top[plate] = table + 125.0, table
        hm.extent[plate] = np.nan
        hm._solid_cache = None

        cell.gripper.command(36.0, 200.0, 50.0)                          # the jaws on the 36 mm handle
        for _ in range(round(1.0 / ex.period)):
            cell.advance(ex.period)
        spec = ex.spec("screwdriver")
        in_tcp = np.linalg.inv(spec.grasp_in_object())
        ex.world.forget("screwdriver")
        ex.state.held = Held("screwdriver", below_mm=float(in_tcp[2, 3]), in_tcp=in_tcp)
        step = SimpleNamespace(params={"clearance_mm": 15.0, "hover_mm": 100.0, "speed_mm_s": 60.0},
                               target="tray", index=0)
        T = place_pose(ex, step, ex.world.estimate("tray", ex.now()))

        column = np.array([T + np.diag([0.0, 0.0, 0.0, 0.0]) + np.pad([[0.0], [0.0], [dz], [0.0]], ((0, 0), (3, 0)))
                           for dz in np.arange(0.0, 101.0, 5.0)])
        assert tool_contact(column, ex.tool(), ex.obstacles()) is None, "the lowering clears the plate"
        local = np.linalg.inv(T_tray) @ T @ in_tcp                          # the screwdriver's frame in the tray's
        half = np.asarray(ex.spec("tray").container.inner_size_mm) / 2.0
        corners = np.c_[spec.footprint_corners_mm(), np.zeros(4), np.ones(4)] @ local.T
        assert (np.abs(corners[:, :2]) <= half).all(), "inside the tray"
    finally:
        cell.close()

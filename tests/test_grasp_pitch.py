"""Pitched grasps beside a shelf's plate: offered when every top-down grasp is blocked, refused when nothing
clears, and the grasp check's contact geometry with the tool tilted about its jaw axis.

The plate is the library's shelf as a tagged solid, set with its edge across the screwdriver's handle: the
gripper body (its lower face 87 mm above the TCP, 130 mm along the jaws) and the camera housing meet the plate
150 mm above the table while the fingers would fit under it.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from arrc_bt import grasping
from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.manipulation import manipulation
from arrc_bt.objects import load_objects
from arrc_bt.safety.collision import Obstacles, ToolModel

CONFIG = load_config()
LIBRARY = load_objects(CONFIG.objects_file)
TABLE_Z = float(LIBRARY.table.top_z_mm)
JAW_MARGIN = CONFIG.robot.executor.jaw_margin_mm
TOOL_AT = functools.lru_cache(maxsize=8)(functools.partial(ToolModel.build, CONFIG))


def _world_with_plate(edge_x_mm: float, T_obj: np.ndarray) -> Obstacles:
    """The table and the shelf, open towards the object's +x, its plate covering object x < ``edge_x_mm``."""
    world = Obstacles(TABLE_Z, ((100.0, -400.0), (800.0, 400.0)), manipulation(CONFIG).collision)
    depth = LIBRARY["shelf"].all_parts()[1].size_mm[1]                       # the plate's 150 mm front to back
    at = T_obj @ np.array([edge_x_mm - depth / 2.0, 0.0, 0.0, 1.0])
    yaw = math.degrees(math.atan2(T_obj[1, 0], T_obj[0, 0])) - 90.0         # the shelf's open +y along object +x
    world.add_object("shelf", LIBRARY["shelf"], kin.pose((at[0], at[1], TABLE_Z), (0.0, 0.0, yaw)))
    return world


def _clearing(label: str, T_obj: np.ndarray, world: Obstacles) -> dict[float, int]:
    """Per tool pitch, how many grasps (both yaws of each) come down their tool axis without touching."""
    spec, out = LIBRARY[label], {}
    for g in grasping.grasps(spec, CONFIG):
        if not g.feasible:
            continue
        G = T_obj @ g.in_object
        for H in (G, G @ np.diag([-1.0, -1.0, 1.0, 1.0])):                    # the other yaw, same tool axis
            clear = grasping.descent_contact(spec, H, T_obj, world, TOOL_AT, CONFIG, JAW_MARGIN) is None
            out[g.pitch_deg] = out.get(g.pitch_deg, 0) + clear
    return out


@pytest.mark.parametrize("yaw_deg", [0.0, 65.0, -140.0])
def test_a_pitched_grasp_is_offered_when_the_plate_blocks_every_top_down_one(yaw_deg):
    T_obj = kin.pose((450.0, 20.0, TABLE_Z), (0.0, 0.0, yaw_deg))
    clearing = _clearing("screwdriver", T_obj, _world_with_plate(0.0, T_obj))   # the handle's front 40 mm out
    assert clearing.get(0.0, 0) == 0, clearing                                  # the body or camera meets it
    assert clearing.get(20.0, 0) + clearing.get(35.0, 0) > 0, clearing
    tilts = [g.pitch_deg for g in grasping.grasps(LIBRARY["screwdriver"], CONFIG) if g.feasible]
    assert tilts == sorted(tilts) and tilts[0] == 0.0          # top-down first, then each tilt in turn


def test_nothing_clears_an_object_wholly_under_the_plate_and_the_refusal_says_what_was_tried():
    T_obj = kin.pose((450.0, 0.0, TABLE_Z), (0.0, 0.0, 30.0))
    world = _world_with_plate(95.0, T_obj)                      # the box's 70 mm wholly under the plate
    assert sum(_clearing("box", T_obj, world).values()) == 0
    spec = LIBRARY["box"]
    tried = []
    for g in grasping.grasps(spec, CONFIG):
        if g.feasible:
            G = T_obj @ g.in_object
            hit = grasping.descent_contact(spec, G, T_obj, world, TOOL_AT, CONFIG, JAW_MARGIN)
            tried.append((G, f"the {hit.part} would meet {hit.obstacle}"))
    text = grasping.summarise(tried, T_obj)
    assert "pitch 0/20/35 deg" in text and "the shelf" in text, text
    assert grasping.common_obstacle(tried) == "the shelf"


def test_the_check_admits_pads_across_the_handle_at_pitch_and_refuses_jaws_off_level():
    spec = LIBRARY["screwdriver"]
    pitched = [g for g in grasping.grasps(spec, CONFIG) if g.feasible and g.pitch_deg == 35.0
               and g.source.startswith("part 0")]
    assert pitched
    for g in pitched:
        assert abs(g.width_mm - 36.0) < 1.5                                    # across the 36 mm handle
        assert abs(float(g.in_object[2, 1])) < 1e-9                            # the jaws close level
        tips = g.in_object[:3, :3] @ np.array([[sx * 12.0, 0.0, CONFIG.gripper.finger_below_tcp_mm]
                                               for sx in (-1.0, 1.0)]).T + g.in_object[:3, 3:4]
        assert tips[2].min() >= manipulation(CONFIG).grasping.descent_clearance_mm - 1e-6   # tips off the table
    top_down = grasping.check(spec, spec.grasp_in_object(), CONFIG)
    rolled = spec.grasp_in_object() @ kin.pose((0.0, 0.0, 0.0), (20.0, 0.0, 0.0))   # tilted about the pads' width
    verdict = grasping.check(spec, rolled, CONFIG)
    assert top_down.feasible and not verdict.feasible and "off level" in verdict.why


def test_a_pitched_descent_runs_along_the_tool_axis_and_the_hold_levels_back():
    spec = LIBRARY["screwdriver"]
    g = next(g for g in grasping.grasps(spec, CONFIG) if g.feasible and g.pitch_deg == 20.0)
    T_obj = kin.pose((420.0, -60.0, TABLE_Z), (0.0, 0.0, 75.0))
    G = T_obj @ g.in_object
    path = grasping.descent_poses(spec, G, CONFIG)
    axis = -G[:3, 2]
    off = (path[:, :3, 3] - G[:3, 3]) - np.outer((path[:, :3, 3] - G[:3, 3]) @ axis, axis)
    assert np.abs(off).max() < 1e-6 and path[0, 2, 3] > G[2, 3] + spec.height_mm()   # up the axis, above the top
    level, tilt = grasping.level_hold(np.linalg.inv(G) @ T_obj, G[:3, :3])
    assert abs(grasping.pitch_deg(G @ np.linalg.inv(tilt)) - 0.0) < 1e-6            # the frame it levels to
    assert np.allclose(level[:3, 2], [0.0, 0.0, -1.0])                              # the object upright in it


def test_the_hold_levels_back_by_the_grasp_s_pitch_not_the_tool_s_pitch_now():
    """An arc view on the way to the tray tilts the tool 50 deg with a bottle held top-down: the placement must
    still set it down as it was picked (no tilt), and a grasp pitched 20 deg levels back by exactly 20 deg."""
    from types import SimpleNamespace

    from arrc_bt.actions.place_on import held_level
    from arrc_bt.state import Held, TaskState

    spec = LIBRARY["bottle"]
    T_obj = kin.pose((420.0, -60.0, TABLE_Z), (0.0, 0.0, 30.0))
    arc_view = kin.pose((300.0, 0.0, 300.0), (0.0, 180.0 - 50.0, 0.0))           # the tool tilted for a look
    for g in (next(g for g in grasping.grasps(spec, CONFIG) if g.feasible and g.pitch_deg == p) for p in (0.0, 20.0)):
        G = T_obj @ g.in_object
        state = TaskState()
        state.held = Held("bottle", 100.0, np.linalg.inv(G) @ T_obj)
        state.target("bottle").grasp = G
        ex = SimpleNamespace(state=state, tcp=lambda view=arc_view: view)
        level, tilt = held_level(ex, spec)
        assert abs(math.degrees(math.acos(np.clip(tilt[0, 0], -1, 1))) - g.pitch_deg) < 1e-6
        assert np.allclose(level[:3, 2], [0.0, 0.0, -1.0])          # the bottle upright in the level frame

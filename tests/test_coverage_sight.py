"""Line of sight in the coverage map: a shelf's plate hides the cells under it from a view from above, not from
a low oblique view that passes under it; what is hidden is reported with where it is."""

from __future__ import annotations

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.actions.scan_area import oblique_views
from arrc_bt.config import load_config
from arrc_bt.coverage import CoverageMap
from arrc_bt.height_map import HeightMap
from arrc_bt.objects import load_objects
from arrc_bt.perception import hand_eye_matrix

CONFIG = load_config()
TABLE = load_objects(CONFIG.objects_file).table
Z0 = TABLE.top_z_mm
#: a plate 150 mm above the table over x 420..540, y -60..60 (its open side towards +y), 10 mm thick
PLATE = {"x": (420.0, 540.0), "y": (-60.0, 60.0), "under": Z0 + 150.0, "top": Z0 + 160.0}
UNDER = np.array([480.0, 0.0])                      # a cell under the plate's middle


def _height_map(gap_seen: bool) -> HeightMap:
    """The table seen everywhere, the plate's top seen; with ``gap_seen`` an oblique look has carved the space
    under it (the plate is then solid over [underside, top] only)."""
    hm = HeightMap.for_table(CONFIG, TABLE.center_xy_mm, TABLE.size_mm[:2], Z0)
    gx, gy = hm.cell_centres()
    plate = (gx >= PLATE["x"][0]) & (gx <= PLATE["x"][1]) & (gy >= PLATE["y"][0]) & (gy <= PLATE["y"][1])
    hm.known[:] = True
    hm.top[:] = Z0
    hm.top[plate] = PLATE["top"]
    if gap_seen:
        hm.over_lo[plate] = PLATE["under"]
        hm.base_top[plate] = Z0
    return hm


def _map(hm: HeightMap | None, height: float = Z0 + 40.0) -> CoverageMap:
    cover = CoverageMap.for_table(CONFIG, tuple(TABLE.center_xy_mm), tuple(TABLE.size_mm[:2]), (height,))
    cover.sight, cover.allow_mm = hm, 9.0
    return cover


def _under_plate(cover: CoverageMap) -> np.ndarray:
    c = cover.cells
    return (c[:, 0] > PLATE["x"][0] + 15) & (c[:, 0] < PLATE["x"][1] - 15) & (c[:, 1] > PLATE["y"][0] + 15) \
        & (c[:, 1] < PLATE["y"][1] - 15)


def _top_down_camera() -> np.ndarray:
    T_flange_tcp = np.eye(4)
    T_flange_tcp[:3, 3] = CONFIG.gripper.tcp_offset_mm
    tcp = kin.down_pose((UNDER[0] - 80.0, UNDER[1], CONFIG.robot.scan.horizontal.height_mm), 0.0)
    return tcp @ np.linalg.inv(T_flange_tcp) @ hand_eye_matrix(CONFIG.camera.hand_eye)


def _oblique_camera(azimuth_deg: float) -> np.ndarray:
    """A camera 40 degrees above the table looking at the cell under the plate from ``azimuth_deg``."""
    aim = np.array([*UNDER, Z0 + 40.0])
    views = oblique_views(aim, (40.0,), 420.0, 15.0)
    return views[round(azimuth_deg / 15.0) % len(views)]


@pytest.mark.parametrize("gap_seen", [False, True])
def test_a_plate_hides_the_cells_under_it_from_a_view_from_above(gap_seen):
    """The view from above has the plate's cells in its image; none of those under it counts as seen, they are
    hidden, and the record says where (under an overhang only when the map cannot tell the gap from solid)."""
    cover = _map(_height_map(gap_seen))
    T = _top_down_camera()
    under = _under_plate(cover)
    assert cover.in_view(T)[under].all()            # in the image, near enough, not too oblique
    cover.mark(T)
    assert not cover.seen[under].any() and cover.hidden[under].all()
    c = cover.cells
    away = (np.maximum(np.maximum(PLATE["x"][0] - c[:, 0], c[:, 0] - PLATE["x"][1]),
                       np.maximum(PLATE["y"][0] - c[:, 1], c[:, 1] - PLATE["y"][1])) > 80.0) & cover.in_view(T)
    assert away.sum() > 100 and cover.seen[away].all()            # the open table around it is seen
    area = cover.hidden_areas()[0]
    assert abs(area["xy_mm"][0] - UNDER[0]) <= 20 and abs(area["xy_mm"][1] - UNDER[1]) <= 20
    assert "hidden" in cover.hidden_note() and f"({area['xy_mm'][0]}, {area['xy_mm'][1]}) mm" in cover.hidden_note()
    assert cover.to_json()["hidden_cells"] == int(cover.hidden.sum()) > 0


def test_an_oblique_view_under_the_plate_sees_the_cell_a_view_from_above_does_not():
    """Once a look has carved the space under the plate, a view 40 degrees above the table from the open side
    reads the cell under it; a steep view from the same side passes through the plate itself."""
    hm = _height_map(gap_seen=True)
    cover = _map(hm)
    cell = np.array([[*UNDER, Z0 + 40.0]])
    from_open_side, from_above = _oblique_camera(90.0), _top_down_camera()
    assert not hm.sight_blocked(from_open_side[:3, 3], cell, 9.0)[0]
    assert hm.sight_blocked(from_above[:3, 3], cell, 9.0)[0]
    high = _oblique_camera(90.0).copy()
    high[:3, 3] = cell[0] + 420.0 * np.array([0.0, np.cos(np.radians(75)), np.sin(np.radians(75))])
    assert hm.sight_blocked(high[:3, 3], cell, 9.0)[0]               # steep: through the plate
    cover.mark(from_above)
    before = int(cover.hidden.sum())
    assert cover.mark(from_open_side) > 0
    assert cover.seen[_under_plate(cover) & cover.in_view(from_open_side)].any()
    assert int(cover.hidden.sum()) < before


def test_choosing_views_a_surface_seen_only_from_above_may_have_space_under_it():
    """Before any look under the plate the map cannot tell it from a solid block: counting what a view saw it
    is solid (hidden), choosing where to look next it may be thin, so the view under it is worth trying."""
    hm = _height_map(gap_seen=False)
    cover = _map(hm)
    cover.mark(_top_down_camera())
    side = _oblique_camera(90.0)
    assert cover.gains([side])[0] == 0 or not cover.sees(side)[_under_plate(cover)].any()
    assert cover.sees(side, choosing=True)[_under_plate(cover)].any()
    assert cover.best_view([_top_down_camera(), side], choosing=True) == 1


def test_without_a_height_map_nothing_blocks_a_view():
    cover = _map(None)
    T = _top_down_camera()
    assert cover.mark(T) == int(cover.in_view(T).sum()) > 0 and not cover.hidden.any()


def test_the_ends_of_something_lying_with_a_missing_objects_length_are_where_its_tag_may_face():
    """A bottle lying on its side (its cap tag facing along its length, unread from above) among a known box and
    an unknown short object: the search aims at the lying bottle's two ends, from beyond each, at half its
    height; not at the box (known), the short object (not the bottle's length), nor for a tray (it cannot lie
    on its side)."""
    from types import SimpleNamespace

    from arrc_bt.actions.scan_area import lying_ends
    from arrc_bt.objects import load_objects

    objects = load_objects(CONFIG.objects_file)
    hm = HeightMap.for_table(CONFIG, TABLE.center_xy_mm, TABLE.size_mm[:2], Z0)
    gx, gy = hm.cell_centres()
    hm.known[:] = True
    hm.top[:] = Z0
    centre, axis = np.array([450.0, 100.0]), np.array([np.cos(np.radians(30.0)), np.sin(np.radians(30.0))])
    along = (gx - centre[0]) * axis[0] + (gy - centre[1]) * axis[1]
    across = -(gx - centre[0]) * axis[1] + (gy - centre[1]) * axis[0]
    length = objects["bottle"].height_mm()
    hm.top[(np.abs(along) <= length / 2) & (np.abs(across) <= 33.0)] = Z0 + 66.0           # the bottle, lying
    box_xy = np.array([300.0, -150.0])
    hm.top[(np.abs(gx - box_xy[0]) <= 45) & (np.abs(gy - box_xy[1]) <= 45)] = Z0 + 90.0    # the box, known
    hm.top[(np.abs(gx - 550.0) <= 40) & (np.abs(gy + 200.0) <= 40)] = Z0 + 60.0            # something short
    world = SimpleNamespace(labels=lambda: ["box"],
                            estimate=lambda label, now: SimpleNamespace(position_mm=(*box_xy, Z0 + 90.0)))
    ex = SimpleNamespace(height_map=lambda: hm, world=world, objects=objects, now=lambda: 0.0)

    ends = lying_ends(ex, ["bottle"])
    assert len(ends) == 2, ends
    for aim, outward, label in ends:
        assert label == "bottle" and abs(abs(float(np.dot(outward, axis))) - 1.0) < 0.05
        reach = float(np.dot(aim[:2] - centre, outward))           # beyond the middle, towards the end aimed at
        assert abs(reach - length / 2) < 2 * hm.cell_mm and abs(aim[2] - (Z0 + 33.0)) < 1.0
    assert {round(float(np.sign(np.dot(o, axis)))) for _a, o, _l in ends} == {-1, 1}
    assert lying_ends(ex, ["tray"]) == [] and lying_ends(ex, ["box"]) == []     # neither lies on its side
    hm.top[(np.abs(gx - 550.0) <= 40) & (np.abs(gy + 200.0) <= 40)] = Z0
    hm.top[(np.abs(gx - 250.0) <= 110) & (np.abs(gy + 200.0) <= 80)] = Z0 + 66.0         # the bottle's length, wider
    assert len(lying_ends(ex, ["bottle"])) == 2

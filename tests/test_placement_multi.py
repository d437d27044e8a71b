"""Several objects into one place: each thing counted once (an object placed this run and its own depth blob are
one occupant), the packing estimate that decides what fits, and free spots on the table itself."""

from __future__ import annotations

import math

import numpy as np
import pytest

from arrc_bt.config import load_config
from arrc_bt.manipulation import manipulation
from arrc_bt.objects import load_objects
from arrc_bt.placement import Occupant, depth_occupants, face_spots, free_spots, pack, placement_box, surface_spots
from executors import PlacementExecutor

CONFIG = load_config()
LIBRARY = load_objects(CONFIG.objects_file)
HALF_TRAY = np.asarray(LIBRARY["tray"].container.inner_size_mm, float) / 2.0
GAP = manipulation(CONFIG).placement.gap_mm
FINGERS = manipulation(CONFIG).fingers
REACH = (CONFIG.gripper.stroke_mm[1] / 2 + FINGERS.finger_thickness_mm, FINGERS.pad_width_mm / 2)


def _rect(cx: float, cy: float, lx: float, ly: float) -> np.ndarray:
    return np.array([[cx - lx / 2, cy - ly / 2], [cx + lx / 2, cy - ly / 2], [cx + lx / 2, cy + ly / 2],
                     [cx - lx / 2, cy + ly / 2]])


def _cells(cx: float, cy: float, lx: float, ly: float, pitch: float = 5.0) -> np.ndarray:
    return np.array([[x, y] for x in np.arange(cx - lx / 2, cx + lx / 2 + 1e-9, pitch)
                     for y in np.arange(cy - ly / 2, cy + ly / 2 + 1e-9, pitch)])


def _footprints(box: np.ndarray, n: int = 12) -> list[tuple[float, np.ndarray]]:
    c = box.mean(axis=0)
    out = []
    for k in range(n):
        a = math.pi * k / n
        R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        out.append((a, (box - c) @ R.T))
    return out


def test_a_placed_object_and_its_own_depth_blob_are_one_occupant_and_the_next_one_fits_beside():
    """The bottle was placed at one end of the tray; depth sees it too, a little smeared. Counted twice, the
    blob (grown by the smear) left no room for the box; counted once, the box goes beside the bottle and an
    untagged sponge elsewhere in the tray still counts."""
    bottle = Occupant("bottle", np.array([-85.0, 0.0]), np.eye(2), np.array([33.0, 33.0]))
    blob = _cells(-85.0, 2.0, 76.0, 74.0)                                    # the bottle as depth saw it
    sponge = _cells(60.0, 50.0, 60.0, 40.0)
    occ = depth_occupants(np.concatenate([blob, sponge]), 5.0, known=[bottle], margin_mm=13.0)
    assert len(occ) == 1 and np.allclose(occ[0].centre, [60.0, 50.0], atol=3.0)
    box = placement_box(_rect(0, 0, 70, 50), REACH)
    spots = [s for s in free_spots(_footprints(box), HALF_TRAY, [bottle, *occ], 5.0, pack=GAP)
             if s.clearance_mm >= GAP]
    assert spots, "the box fits beside the bottle"
    assert spots[0].xy[0] > -85.0 + 33.0 + GAP                              # beside the bottle, not on it


def test_the_packing_estimate_fits_what_the_tray_holds_and_says_why_not_for_the_rest():
    """Some boxes fit the 260 x 170 mm tray with the fingers around each, not four; the reason names what is
    already there, and fingers held high over what stands there leave room for more."""
    box = _rect(0, 0, 70, 50)
    items = [(f"box{i}", box, placement_box(box, REACH), 0.0, 90.0) for i in range(4)]   # fingers low: all count
    packed = pack(items, HALF_TRAY, 10.0, GAP, 30.0, 6)
    fits = [p.label for p in packed if p.spot is not None]
    assert 1 < len(fits) < 4
    for p in packed:
        if p.spot is None:
            assert "no free space" in p.why and fits[0] in p.why
    for a in range(len(fits)):                                               # the estimate's spots do not overlap
        for b in range(a + 1, len(fits)):
            sa, sb = packed[a].spot, packed[b].spot
            assert np.linalg.norm(sa.xy - sb.xy) > 50.0
    high = [(label, own, box_, 200.0, top) for label, own, box_, _, top in items]   # fingers over the boxes' tops
    assert sum(p.spot is not None for p in pack(high, HALF_TRAY, 10.0, GAP, 30.0, 6)) > len(fits)


def test_a_free_spot_on_the_table_is_the_nearest_clear_of_what_stands_there():
    """On the table the held box goes down near where it was (here a spot taken by a can and the tray), at the
    nearest spot keeping the gap to both and inside the reachable region."""
    lo, hi = np.array([200.0, -300.0]), np.array([650.0, 300.0])
    near = np.array([400.0, 0.0])
    can = Occupant("can", near.copy(), np.eye(2), np.array([33.0, 33.0]))
    tray = Occupant("tray", np.array([400.0, -160.0]), np.eye(2), np.array([135.0, 90.0]))
    box = placement_box(_rect(0, 0, 70, 50), REACH)
    spots = surface_spots(_footprints(box), near, lo, hi, [can, tray], 10.0, GAP, 150.0)
    assert spots
    best = spots[0]
    corners = dict(_footprints(box))[best.yaw] + best.xy
    for occ in (can, tray):
        local = (corners - occ.centre) @ occ.rotation
        assert not (np.abs(local) < occ.half).all(axis=1).any()
    assert (corners >= lo + GAP - 1e-6).all() and (corners <= hi - GAP + 1e-6).all()
    assert np.linalg.norm(best.xy - near) < 150.0
    assert best.xy[1] > 0.0                                                  # away from the tray side
    assert surface_spots(_footprints(box), near, near - 1.0, near + 1.0, [], 10.0, GAP, 150.0) == []


def test_place_on_the_table_goes_down_at_the_nearest_free_spot_upright_and_reachable(monkeypatch):
    """"Pick up the box and put it on the table" with a can where the box stood: the box goes down beside the
    can, at the table's height plus the clearance, and the event names what was avoided. (The lowering's
    swept-volume check is the gate's, tested with the collision model.)"""
    from types import SimpleNamespace

    from arrc_bt.actions import place_on
    from arrc_bt.actions.place_on import table_pose

    monkeypatch.setattr(place_on, "_lowering_clear", lambda *_: True)
    monkeypatch.setattr(place_on, "_rise_clear", lambda *_: True)
    monkeypatch.setattr(place_on, "_column_clear", lambda *_: True)

    def est(label, x, y):
        tag = LIBRARY[label].tag_in_object()
        return SimpleNamespace(position=np.array([x, y, 0.0]) + tag[:3, 3], yaw_deg=0.0, last_seen=0.0)

    ex = PlacementExecutor("box", {"can": est("can", 400.0, 100.0), "tray": est("tray", 450.0, -180.0)}, below_mm=65.0)
    step = SimpleNamespace(params={"clearance_mm": 10.0, "hover_mm": 100.0, "speed_mm_s": 80.0}, target="table")
    near = np.array([400.0, 100.0])
    T = table_pose(ex, step, near)
    assert T[2, 3] == LIBRARY.table.top_z_mm + 65.0 + 10.0
    box_xy = (T @ ex.state.held.in_tcp)[:2, 3]
    assert GAP + 33.0 <= np.linalg.norm(box_xy - near) <= 150.0              # beside the can, near where it was
    (_kind, info), = [e for e in ex.events if e[0] == "place_free_space"]
    assert set(info["occupants"]) == {"can", "tray"} and info["clearance_mm"] >= GAP


def test_a_long_object_grasped_off_its_axes_still_fits_a_turned_tray_with_more_to_come():
    """The screwdriver with its shaft is 230 mm long, the tray 260 mm inside: with 15 mm to each wall it fits only
    squared with the tray's sides. Held 3 degrees off its axes, over a tray turned 37 degrees (no multiple of the
    15-degree yaw steps from the TCP's), the placement still finds the squared yaw."""
    from arrc_bt import kinematics as kin
    from arrc_bt.actions.place_on import beside
    from arrc_bt.kinematics import pose
    from arrc_bt.state import Held

    ex = PlacementExecutor("box", {}, below_mm=65.0)
    turn = np.eye(4)
    turn[:3, :3] = kin.rot_z(math.radians(3.0))
    ex.state.held = Held("screwdriver", below_mm=24.0, in_tcp=np.linalg.inv(LIBRARY["screwdriver"].grasp_in_object())
                         @ turn)
    T_tray = pose((450.0, -150.0, LIBRARY.table.top_z_mm), (0, 0, 37))
    poses = beside(ex, LIBRARY["screwdriver"], LIBRARY["tray"], T_tray, [], pack=True, clearance_mm=10.0)
    assert poses
    T_obj = np.linalg.inv(T_tray) @ poses[0] @ ex.state.held.in_tcp             # the screwdriver in the tray frame
    corners = np.c_[LIBRARY["screwdriver"].footprint_corners_mm(), np.zeros(4), np.ones(4)] @ T_obj.T
    assert (np.abs(corners[:, :2]) <= HALF_TRAY - GAP + 0.5).all()


def test_a_second_object_onto_a_lid_goes_beside_what_already_stands_there():
    """A 36 mm cube already stands at one end of a 120 x 70 mm lid: the next cube goes to the other end,
    keeping the gap, not onto the first (the face has no walls: it may come near the edge, the stability check
    judges that); with the lid full there is no spot."""
    first = Occupant("cube", np.array([-38.0, 0.0]), np.eye(2), np.array([18.0, 18.0]), 36.0)
    cube = _rect(0, 0, 36, 36)
    lo, hi = np.array([-60.0, -35.0]), np.array([60.0, 35.0])
    spots = face_spots(_footprints(cube, 6), lo, hi, [first], 5.0, GAP)
    assert spots and all(s.clearance_mm >= GAP - 0.5 for s in spots)
    assert spots[0].xy[0] - 18.0 >= -38.0 + 18.0 + GAP - 0.5                 # beside the first, the gap kept
    assert abs(spots[0].xy[1]) <= 5.0                                        # as far on the face as it goes
    second = Occupant("block", np.array([38.0, 0.0]), np.eye(2), np.array([18.0, 18.0]), 36.0)
    assert face_spots(_footprints(cube, 6), lo, hi, [first, second], 5.0, GAP) == []


def test_an_object_moved_aside_goes_down_clear_of_the_move_it_blocked(monkeypatch):
    """The move-aside replan puts a blocker on the table with ``away_from``: the spot keeps from that object's
    footprint (here the tray, picked from right beside it) the reach of the part of the tool that comes down to
    the box's top there (the gripper body: the box's 90 mm top is under the camera housing), where without it
    the box goes down at the nearest free spot, next to the tray."""
    from types import SimpleNamespace

    from arrc_bt.actions import place_on
    from arrc_bt.actions.place_on import _tool_parts, table_pose
    from arrc_bt.placement import _edge_points, _gap, occupant, work_clearance_mm

    monkeypatch.setattr(place_on, "_lowering_clear", lambda *_: True)
    monkeypatch.setattr(place_on, "_rise_clear", lambda *_: True)
    monkeypatch.setattr(place_on, "_column_clear", lambda *_: True)

    def est(label, x, y):
        tag = LIBRARY[label].tag_in_object()
        return SimpleNamespace(position=np.array([x, y, LIBRARY.table.top_z_mm]) + tag[:3, 3], yaw_deg=0.0,
                               last_seen=0.0)

    near = np.array([450.0, -40.0])                                       # just beside the tray's +y side
    top = LIBRARY.table.top_z_mm
    aside, part = work_clearance_mm(_tool_parts(CONFIG), top, top + LIBRARY["box"].height_mm(), GAP)
    assert part == "gripper body"
    gaps = {}
    for away in (None, "tray"):
        ex = PlacementExecutor("box", {"tray": est("tray", 450.0, -180.0)}, below_mm=65.0)
        params = {"clearance_mm": 10.0, "hover_mm": 100.0, "speed_mm_s": 80.0, **({"away_from": away} if away else {})}
        T = table_pose(ex, SimpleNamespace(params=params, target="table", index=0), near)
        corners = np.c_[LIBRARY["box"].footprint_corners_mm(), np.zeros(4), np.ones(4)]
        box = (T @ ex.state.held.in_tcp @ corners.T).T[:, :2]
        T_tray = ex.object_pose("tray", ex.world.estimate("tray", 0.0))
        tray = occupant("tray", T_tray, *LIBRARY["tray"].bounds_mm())
        gaps[away] = float(_gap(np.zeros((1, 2)), _edge_points(box), box, tray)[0])
    assert GAP - 1.0 <= gaps[None] < aside                                 # the nearest spot: beside the tray
    assert gaps["tray"] >= aside - 1.0                                     # moved aside: clear of it


@pytest.mark.parametrize("key, value", [("table_window_mm", -5), ("lowering_checks", 0), ("release_settle_s", 0)])
def test_the_placement_keys_are_checked_naming_the_file_and_the_key(tmp_path, key, value):
    import shutil
    from pathlib import Path

    import yaml

    from arrc_bt.config import ConfigError

    root = tmp_path / "config"
    shutil.copytree(Path(CONFIG.root), root)
    data = yaml.safe_load((root / "manipulation.yaml").read_text())
    data["placement"][key] = value
    (root / "manipulation.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=rf"manipulation.yaml: placement.{key}: must be > 0"):
        manipulation(load_config(root))


def test_onto_a_lid_that_already_holds_something_the_placement_keeps_clear_of_it_or_refuses(monkeypatch):
    """The 95 x 62 mm lid of the tea box: with nothing on it the box stands on it; with a cube this run set down
    on it the placements searched keep the gap to the cube (the box used to be lowered onto it), and beside it
    the box would overhang too far to stand: refused with the numbers."""
    from types import SimpleNamespace

    from arrc_bt import kinematics as kin
    from arrc_bt.actions import place_on
    from arrc_bt.actions.place_on import place_pose

    monkeypatch.setattr(place_on, "_lowering_clear", lambda *_: True)
    monkeypatch.setattr(place_on, "_rise_clear", lambda *_: True)
    monkeypatch.setattr(place_on, "_column_clear", lambda *_: True)
    tag = LIBRARY["tea_box"].tag_in_object()
    top = LIBRARY.table.top_z_mm
    est = SimpleNamespace(position=np.array([420.0, 0.0, top]) + tag[:3, 3], yaw_deg=0.0, last_seen=0.0)
    step = SimpleNamespace(params={"clearance_mm": 10.0, "hover_mm": 100.0, "speed_mm_s": 80.0}, target="tea_box",
                           index=0)
    ex = PlacementExecutor("box", {"tea_box": est}, below_mm=65.0)
    T = place_pose(ex, step, est)                                          # an empty lid: it stands there
    assert T[2, 3] == pytest.approx(LIBRARY.table.top_z_mm + LIBRARY["tea_box"].height_mm() + 65.0 + 10.0)
    ex = PlacementExecutor("box", {"tea_box": est}, below_mm=65.0)
    lid = LIBRARY.table.top_z_mm + LIBRARY["tea_box"].height_mm()
    ex.placed["cube"] = kin.pose((400.0, 0.0, lid), (0.0, 0.0, 0.0))       # set down on the lid earlier
    with pytest.raises(Exception, match=r"'box' would not stand on 'tea_box'.*47 %"):
        place_pose(ex, step, est)
    (_kind, info), = [e for e in ex.events if e[0] == "place_free_space"]
    assert info["target"] == "tea_box" and info["occupants"] == ["cube"] and info["clearance_mm"] >= GAP - 0.5

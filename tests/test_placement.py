"""Placement that knows what is there: free space in a container beside what already stands in it."""

from __future__ import annotations

import math

import numpy as np

from arrc_bt.config import load_config
from arrc_bt.kinematics import pose
from arrc_bt.manipulation import manipulation
from arrc_bt.objects import load_objects
from arrc_bt.placement import Occupant, free_spots, inside, occupant

CONFIG = load_config()
LIBRARY = load_objects(CONFIG.objects_file)
HALF_TRAY = np.asarray(LIBRARY["tray"].container.inner_size_mm, float) / 2.0
GAP = manipulation(CONFIG).placement.gap_mm


def _box(length: float, width: float) -> np.ndarray:
    return np.array([[-length / 2, -width / 2], [length / 2, -width / 2], [length / 2, width / 2],
                     [-length / 2, width / 2]])


def _yaws(length: float, width: float, n: int = 8) -> list[tuple[float, np.ndarray]]:
    out = []
    for k in range(n):
        a = math.pi * k / n
        R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        out.append((a, _box(length, width) @ R.T))
    return out


def _gap(spot_xy, corners, occ: Occupant) -> float:
    """Brute-force gap between the placed footprint and the occupant, on densely sampled outlines."""
    def outline(c):
        return np.concatenate([c[i] + np.linspace(0, 1, 200)[:, None] * (c[(i + 1) % 4] - c[i]) for i in range(4)])
    a, b = outline(corners + spot_xy), outline(occ.corners())
    return float(np.min(np.linalg.norm(a[:, None] - b[None], axis=-1)))


def test_an_empty_container_places_in_the_middle():
    spots = free_spots(_yaws(70, 50), HALF_TRAY, [], 5.0)
    assert np.allclose(spots[0].xy, 0.0, atol=5.0)


def test_the_second_object_goes_beside_the_first_not_onto_it():
    """A bottle (66 mm) stands in the middle of the tray: the box's footprint goes where it keeps the gap to
    the bottle and to the walls, and nowhere overlapping."""
    bottle = occupant("bottle", pose((0.0, 0.0, 0.0), (0, 0, 20)), *LIBRARY["bottle"].bounds_mm())
    assert inside(bottle, HALF_TRAY)
    footprints = _yaws(70, 50)
    spots = free_spots(footprints, HALF_TRAY, [bottle], 5.0)
    best = spots[0]
    assert best.clearance_mm >= GAP
    corners = dict((y, c) for y, c in footprints)[best.yaw]
    assert _gap(best.xy, corners, bottle) >= GAP - 1.0
    assert np.all(np.abs(corners + best.xy) <= HALF_TRAY - GAP + 1e-6)


def test_packing_leaves_the_rest_of_the_container_free():
    """With more objects to come, the first goes to one end of the tray's long side."""
    spots = free_spots(_yaws(70, 50), HALF_TRAY, [], 5.0, pack=GAP)
    assert abs(spots[0].xy[0]) >= HALF_TRAY[0] - 35 - GAP - 5.0 - 1e-6 or abs(spots[0].xy[0]) > 60


def test_a_full_container_has_no_free_spot():
    """Something filling the tray leaves no spot with the gap (the placement then refuses, naming it)."""
    slab = Occupant("slab", np.zeros(2), np.eye(2), HALF_TRAY - 10.0)
    spots = free_spots(_yaws(70, 50), HALF_TRAY, [slab], 5.0)
    assert all(s.clearance_mm < GAP for s in spots)


def test_what_depth_sees_in_the_container_is_grouped_into_occupants_and_flyers_are_not():
    from arrc_bt.placement import depth_occupants

    a = np.array([[x, y] for x in np.arange(-60, -19, 5.0) for y in np.arange(-10, 31, 5.0)])   # 45 x 45 mm
    b = np.array([[x, y] for x in np.arange(50, 81, 5.0) for y in np.arange(-40, -29, 5.0)])    # 35 x 15 mm
    flyer = np.array([[0.0, 70.0]])
    occ = sorted(depth_occupants(np.concatenate([a, b, flyer]), 5.0), key=lambda o: o.centre[0])
    assert len(occ) == 2
    assert np.allclose(occ[0].centre, [-40, 10]) and np.allclose(occ[0].half, [22.5, 22.5])
    assert np.allclose(occ[1].centre, [65, -35]) and np.allclose(occ[1].half, [17.5, 7.5])


def test_an_untagged_thing_in_the_tray_seen_in_depth_takes_its_space():
    """A sponge lies in the tray with no tag: the height map sees it; the placement goes beside it, never onto it,
    and the tray's floor and walls are not occupants."""
    from types import SimpleNamespace

    from arrc_bt.actions.place_on import _seen_in_depth
    from arrc_bt.height_map import HeightMap

    table = LIBRARY.table
    hm = HeightMap.for_table(CONFIG, table.center_xy_mm, table.size_mm[:2], table.top_z_mm)
    T_tray = pose((460.0, -150.0, table.top_z_mm), (0, 0, 30))
    gx, gy = hm.cell_centres()
    local = np.stack([gx - 460.0, gy + 150.0], axis=-1) @ T_tray[:2, :2]               # cells in the tray frame
    in_tray = (np.abs(local) <= np.asarray(LIBRARY["tray"].container.inner_size_mm) / 2 + 5).all(axis=-1)
    sponge = (np.abs(local - [60.0, 20.0]) <= [47.5, 32.5]).all(axis=-1)
    hm.known[in_tray] = True
    hm.top[in_tray] = table.top_z_mm + 6.0                                             # the floor
    walls = (np.abs(local) > np.asarray(LIBRARY["tray"].container.inner_size_mm) / 2).any(axis=-1)
    hm.top[in_tray & walls] = table.top_z_mm + 35
    hm.top[sponge] = table.top_z_mm + 6.0 + 30.0
    occ = _seen_in_depth(SimpleNamespace(world=SimpleNamespace(height_map=hm)), LIBRARY["tray"], T_tray)
    assert len(occ) == 1 and np.allclose(occ[0].centre, [60.0, 20.0], atol=5.0)
    spots = free_spots(_yaws(70, 50), HALF_TRAY, occ, 5.0)
    corners = dict((y, c) for y, c in _yaws(70, 50))[spots[0].yaw]
    assert spots[0].clearance_mm >= GAP and _gap(spots[0].xy, corners, occ[0]) >= GAP - 1.0


def test_a_plan_placing_several_objects_is_judged_on_every_one_of_them():
    """"Put the bottle and the box on the tray" declares only the box (a plan may say less than it does): each
    PLACE_ON step still derives its own condition, so the task succeeds only with both in the tray."""
    from arrc_bt import success
    from arrc_bt.plan import validate

    steps = []
    for label in ("bottle", "box"):
        steps += [{"action": a, "params": {**p, "timeout_sec": 10, "retries": 0}} for a, p in (
            ("APPROACH_OBJECT", {"target": label}), ("DESCEND_TO_GRASP", {"target": label}), ("CLOSE_GRIPPER", {}),
            ("PLACE_ON", {"target": "tray"}), ("OPEN_GRIPPER", {}))]
    plan = validate({"goal": "both", "steps": steps, "success": [{"placed": {"object": "box", "on": "tray"}}]},
                    CONFIG)
    conditions, _ = success.for_plan(plan)
    placed = {c["placed"]["object"] for c in conditions if "placed" in c and c["placed"]["on"] == "tray"}
    assert placed == {"bottle", "box"}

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

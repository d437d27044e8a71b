"""What depth sees as occupants of the table or a container: as big as what it covers, not its bounding box
(``family_shelf_clutter`` seed 80: the shelf's plate and the tray beside it were one cluster, and its 275 x 390 mm
bounding box took the free table around both)."""

from __future__ import annotations

import numpy as np

from arrc_bt.placement import depth_occupants, surface_spots


def _cells(lo: tuple[float, float], hi: tuple[float, float], pitch: float = 5.0) -> np.ndarray:
    xs, ys = np.arange(lo[0], hi[0] + 1e-9, pitch), np.arange(lo[1], hi[1] + 1e-9, pitch)
    return np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)


def _covered(occupants, xy) -> np.ndarray:
    xy = np.atleast_2d(np.asarray(xy, float))
    return np.any([(np.abs(xy - o.centre) <= o.half + 1e-6).all(axis=1) for o in occupants], axis=0)


def _tray_and_plate() -> np.ndarray:
    """A tray's four walls (280 x 190 mm outside, 5 mm thick, what depth sees of it above the table band) and a
    180 x 150 mm plate overlapping its +x, +y corner and reaching 110 mm past its +y wall: one 8-connected
    cluster, L-shaped."""
    walls = [_cells((0, 0), (280, 5)), _cells((0, 185), (280, 190)), _cells((0, 0), (5, 190)),
             _cells((275, 0), (280, 190))]
    return np.unique(np.concatenate([*walls, _cells((200, 150), (380, 300))]), axis=0)


def test_a_cluster_is_as_big_as_what_it_covers_and_what_it_encloses():
    cells = _tray_and_plate()
    occ = depth_occupants(cells, 5.0, where="on the table")
    assert len({o.label for o in occ}) == 1                       # one thing seen, named once
    assert _covered(occ, cells).all()                             # every cell it saw
    assert _covered(occ, [[140.0, 95.0], [60.0, 150.0]]).all()     # the tray's floor, enclosed by its walls
    assert not _covered(occ, [[60.0, 260.0], [330.0, 40.0]]).any()  # the table in the L's two notches


def test_the_table_beside_a_shelf_over_a_tray_is_free_for_a_box():
    """A 70 x 50 mm box (90 x 70 with the open fingers) fits in the notch above the tray beside the plate."""
    occ = depth_occupants(_tray_and_plate(), 5.0, where="on the table")
    box = np.array([[-45.0, -35.0], [45.0, -35.0], [45.0, 35.0], [-45.0, 35.0]])
    spots = surface_spots([(0.0, box)], np.array([100.0, 245.0]), np.array([-200.0, -200.0]),
                          np.array([600.0, 400.0]), occ, 5.0, 15.0, 150.0)
    assert spots, "the notch is free"
    x, y = spots[0].xy
    assert 190.0 + 15.0 + 35.0 - 1.0 <= y <= 300.0 - 15.0 - 35.0 + 1.0 and x <= 200.0 - 15.0 - 45.0 + 1.0

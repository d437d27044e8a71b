"""The placement yaw among equally good ones: the one the wrist is already at, so the lowering does not turn it.

A bottle's footprint is a square: it fits the tray equally at four yaws a quarter turn apart, and which one
ranked first was left to rounding noise. The pick from the hover pose after the look could then differ from
the hover's own yaw by 90 degrees, and the lowering turned the wrist with the bottle held (multi-object eval,
cluttered seed 268: the neck squeezed out of the jaws at the end of that turn; docs/PLACEMENT_SLIPS.md).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from arrc_bt.config import load_config
from arrc_bt.kinematics import pose
from arrc_bt.manipulation import manipulation
from arrc_bt.objects import load_objects
from arrc_bt.placement import free_spots, occupant

CONFIG = load_config()
LIBRARY = load_objects(CONFIG.objects_file)
HALF_TRAY = np.asarray(LIBRARY["tray"].container.inner_size_mm, float) / 2.0
GAP = manipulation(CONFIG).placement.gap_mm


def _footprints(size_xy: tuple[float, float], yaws: list[float],
                tray_yaw: float = 0.0) -> list[tuple[float, np.ndarray]]:
    """The held footprint (centred) at each TCP yaw, in the frame of a container at ``tray_yaw`` (as
    ``place_on.beside`` builds it)."""
    lx, ly = size_xy
    box = np.array([[-lx / 2, -ly / 2], [lx / 2, -ly / 2], [lx / 2, ly / 2], [-lx / 2, ly / 2]])
    out = []
    for y in yaws:
        c, s = math.cos(y - tray_yaw), math.sin(y - tray_yaw)
        out.append((y, box @ np.array([[c, -s], [s, c]]).T))
    return out


def _candidate_yaws(tray_yaw: float, now: float) -> list[float]:
    """The four yaws squared with the tray, then every 15 degrees from the TCP's (``place_on._yaws``' order)."""
    return [tray_yaw + k * math.pi / 2 for k in range(4)] + [now + math.radians(15 * k) for k in range(6)]


def _turn(a: float, b: float) -> float:
    return abs(math.remainder(a - b, math.tau))


@pytest.mark.parametrize("pack", [None, GAP])
@pytest.mark.parametrize("quarter", [0, 1, 2, 3])
def test_a_square_footprint_keeps_the_hovering_yaw(pack: float | None, quarter: int) -> None:
    """Hovering at any of the four squared yaws (the tray itself turned by 0.3 rad), the first spot is at it."""
    bottle = LIBRARY["bottle"].bounds_mm()
    size = (float(bottle[1][0] - bottle[0][0]), float(bottle[1][1] - bottle[0][1]))
    tray_yaw = 0.3
    now = tray_yaw + quarter * math.pi / 2
    spots = free_spots(_footprints(size, _candidate_yaws(tray_yaw, now), tray_yaw), HALF_TRAY, [], 5.0, pack=pack,
                       prefer_yaw=now)
    assert _turn(spots[0].yaw, now) < math.radians(0.5), math.degrees(spots[0].yaw - now)
    # the same places are found, only their order changes
    plain = free_spots(_footprints(size, _candidate_yaws(tray_yaw, now), tray_yaw), HALF_TRAY, [], 5.0, pack=pack)
    assert spots[0].clearance_mm == pytest.approx(plain[0].clearance_mm, abs=0.1)


def test_more_room_still_wins_over_a_smaller_turn() -> None:
    """The 70 x 50 box beside a bottle: hovering at the yaw that fits worse, the roomier yaw still comes first."""
    bottle = occupant("bottle", pose((0.0, 0.0, 0.0), (0, 0, 0)), *LIBRARY["bottle"].bounds_mm())
    yaws = [math.radians(15 * k) for k in range(12)]
    plain = free_spots(_footprints((70.0, 50.0), yaws), HALF_TRAY, [bottle], 5.0)
    worst = min(plain, key=lambda s: s.clearance_mm)
    assert plain[0].clearance_mm > worst.clearance_mm + 1.0          # the case means something
    spots = free_spots(_footprints((70.0, 50.0), yaws), HALF_TRAY, [bottle], 5.0, prefer_yaw=worst.yaw)
    assert spots[0].clearance_mm == pytest.approx(plain[0].clearance_mm, abs=0.1)
